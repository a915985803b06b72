"""ppt-fleet: distributed pseudo-labeling with the `ppt` binary on Ray, into a Hive-partitioned
Parquet dataset (`DEST/source=<source>/log=<log>/part-NNNNN.parquet`)."""

__version__ = "0.1.0"
