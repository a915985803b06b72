"""The job's summary: per source and in total, bags committed, skipped, failed, tracks, rows, wall
seconds and throughput; then every failure with its error. Printed as a table and written as
DEST/_summary.json.

A "bag" in these counts is one (bag, source) labeling. A source's wall seconds run from the start
of its first task to the end of its last one (sources share the cores, so they overlap); the total
is the driver's, from the first task submitted to the last result (engine start-up excluded; it
is reported apart as startup_s). bags/min = committed / wall * 60.
"""

from __future__ import annotations

import time


class _Stats:
    def __init__(self):
        self.committed = 0
        self.skipped = 0
        self.failed = 0
        self.failed_attempts = 0
        self.tracks = 0
        self.rows = 0
        self.task_s = 0.0
        self.first = None
        self.last = None

    def span(self, res: dict) -> None:
        s, f = res.get("started"), res.get("finished")
        if s is not None:
            self.first = s if self.first is None else min(self.first, s)
        if f is not None:
            self.last = f if self.last is None else max(self.last, f)

    def wall(self) -> float:
        return (self.last - self.first) if self.first is not None else 0.0


def _rate(n: int, wall: float) -> float:
    return n / wall * 60 if wall > 0 else 0.0


class Summary:
    def __init__(self, sources: list[str], dest: str):
        self.sources = sources
        self.dest = dest
        self.per = {s: _Stats() for s in sources}
        self.failures: list[dict] = []
        self.engine = None
        self.address = None
        self.cpus = None
        self.startup_s = 0.0
        self.run_s = 0.0
        self.wall_s = 0.0
        self.started = time.time()

    @property
    def n_failed(self) -> int:
        return sum(s.failed for s in self.per.values())

    @property
    def n_skipped(self) -> int:
        return sum(s.skipped for s in self.per.values())

    def committed(self, res: dict) -> None:
        st = self.per[res["source"]]
        st.committed += 1
        st.tracks += res["tracks"]
        st.rows += res["rows"]
        st.task_s += res["seconds"]
        st.span(res)

    def skipped(self, source: str, log: str, rec: dict) -> None:
        self.per[source].skipped += 1

    def attempt_failed(self, res: dict) -> None:
        st = self.per[res["source"]]
        st.failed_attempts += 1
        st.task_s += res.get("seconds", 0.0)
        st.span(res)

    def failed(self, res: dict) -> None:
        st = self.per[res["source"]]
        st.failed += 1
        st.task_s += res.get("seconds", 0.0)
        st.span(res)
        self.failures.append({
            "source": res["source"], "log": res["log"], "bag": res["bag"],
            "attempts": res.get("attempt", 0), "error": res.get("error", ""),
        })

    def _rows(self):
        for name in self.sources:
            st = self.per[name]
            yield name, st.committed, st.skipped, st.failed, st.tracks, st.rows, st.wall(), _rate(st.committed, st.wall())
        tot = list(self.per.values())
        committed = sum(s.committed for s in tot)
        yield ("total", committed, self.n_skipped, self.n_failed, sum(s.tracks for s in tot),
               sum(s.rows for s in tot), self.run_s, _rate(committed, self.run_s))

    def table(self) -> str:
        head = ("source", "committed", "skipped", "failed", "tracks", "rows", "wall s", "bags/min")
        rows = [head] + [
            (n, str(c), str(sk), str(f), str(t), str(r), f"{w:.2f}", f"{b:.1f}")
            for n, c, sk, f, t, r, w, b in self._rows()
        ]
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        lines = []
        for i, r in enumerate(rows):
            if i == len(rows) - 1:
                lines.append("  ".join("-" * w for w in widths))
            lines.append("  ".join(c.ljust(widths[0]) if j == 0 else c.rjust(widths[j]) for j, c in enumerate(r)))
        lines.insert(1, "  ".join("-" * w for w in widths))
        cpus = f", {self.cpus} CPUs" if self.cpus else ""
        lines.append(f"engine {self.engine}{cpus}; start-up {self.startup_s:.2f} s; dataset {self.dest}")
        if self.failures:
            lines.append(f"{len(self.failures)} failed:")
            for f in self.failures:
                tries = f"{f['attempts']} attempt(s)" if f["attempts"] else "not run"
                lines.append(f"  {f['source']} {f['log']} ({f['bag']}), {tries}:")
                lines += ["      " + l for l in f["error"].splitlines()]
        return "\n".join(lines)

    def to_json(self) -> dict:
        per = {}
        total = None
        for n, c, sk, f, t, r, w, b in self._rows():
            row = {"committed": c, "skipped": sk, "failed": f, "tracks": t, "rows": r,
                   "wall_s": round(w, 4), "bags_per_min": round(b, 3)}
            if n == "total":
                total = row
            else:
                row["task_s"] = round(self.per[n].task_s, 4)
                row["failed_attempts"] = self.per[n].failed_attempts
                per[n] = row
        return {
            "schema_version": 1,
            "dest": self.dest,
            "engine": self.engine,
            "address": self.address,
            "cpus": self.cpus,
            "started": self.started,
            "startup_s": round(self.startup_s, 4),
            "run_s": round(self.run_s, 4),
            "wall_s": round(self.wall_s, 4),
            "sources": per,
            "total": total,
            "failures": self.failures,
        }
