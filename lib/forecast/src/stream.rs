//! Training data streamed from disk: `ppt train` holds a bounded part of a dataset at a time,
//! so its memory does not grow with the dataset (issue #17).
//!
//! A dataset is a list of tables ([`ppt_dataset::list_dataset_tables`]: dataset folders,
//! shards, Hive parts). Tables that share a log are read together (a *group*: a log recorded
//! into several shards, or one source per part of the same log), since a log's scenes need all
//! its tracks. Each epoch the groups are shuffled (from the seed and the epoch) and taken in
//! *windows* of at most `window_rows` rows (at least one group); a window's scenes are shuffled
//! and cut into size-bucketed batches ([`crate::train::size_bucketed`]) as the in-memory
//! trainer does, and each scene is cut from the tracks only when its batch is trained
//! ([`SceneCutter`]), so a window holds its tracks, not its scenes (a state is repeated in up to
//! `past_steps + future_steps` scenes). When the whole dataset fits in one window the batches
//! are those of [`crate::train::train`] on the same data, step for step.
//!
//! Before the first epoch one pass reads every table once: it lists the logs (for the
//! validation split), the tracks (for `labeled_fraction`), counts the scenes (for the
//! learning-rate schedule) and keeps the anchors' residuals ([`AnchorSamples`], bounded).
//! Validation streams too, window by window in a fixed order ([`Evaluator`]).
//!
//! Memory: the largest window's tracks plus one batch pool of scenes, the anchor reservoir
//! (at most 20,000 residuals per class), and per dataset only the log names, the table paths
//! and, with `labeled_fraction < 1`, one key per track.

use std::collections::{BTreeMap, BTreeSet};

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use ppt_dataset::{list_dataset_tables, TableRef, TrajectoryTable};

use crate::anchors::{AnchorSamples, Anchors};
use crate::forecast::Forecaster;
use crate::metrics::{Evaluator, MetricsReport};
use crate::scene::{SampleConfig, Scene, SceneCutter};
use crate::split::{kept_track_keys, pick_val_log_names, TrackKey};
use crate::train::{size_bucketed, BatchStep, TrainData};
use crate::ForecastError;

/// Rows of tracks a window holds by default: about 0.2 GB with their grids.
pub const DEFAULT_WINDOW_ROWS: usize = 1_000_000;

/// Validation scenes forecast at a time: their forecasts (K paths per agent) are held until
/// scored, about 3 kB an agent, so this bounds that memory (at 1024 it grew with the validation
/// windows: +32 % peak at 8x the data).
const VAL_CHUNK: usize = 64;

/// How [`DatasetStream::open`] splits and selects the data.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamOptions {
    /// Validation logs; `None`: 20% of the logs drawn from the seed
    /// ([`crate::split::pick_val_logs`]). Not used with `val_roots`.
    pub val_logs: Option<Vec<String>>,
    /// Datasets to validate on instead of a split of the training logs: every table of `roots`
    /// then trains and every table of these validates, whatever their logs (the online trainer
    /// holds back the newest parts of a log it trains on).
    pub val_roots: Vec<std::path::PathBuf>,
    /// Share of the training tracks kept ([`crate::split::select_tracks`]).
    pub labeled_fraction: f64,
    /// Seed of the split, the subset and the group order.
    pub seed: u64,
    /// Most rows of tracks read into one window (a group larger than this is one window).
    pub window_rows: usize,
}

impl Default for StreamOptions {
    fn default() -> Self {
        Self {
            val_logs: None,
            val_roots: Vec::new(),
            labeled_fraction: 1.0,
            seed: 0,
            window_rows: DEFAULT_WINDOW_ROWS,
        }
    }
}

/// Tables read together: every table holding one of the group's logs.
#[derive(Debug, Clone)]
struct Group {
    tables: Vec<TableRef>,
    rows: usize,
    has_val: bool,
    has_train: bool,
    /// `Some(true)`: every track validates, `Some(false)`: every track trains (`val_roots`);
    /// `None`: split by the validation logs.
    role: Option<bool>,
}

/// The tracks of some groups ([`DatasetStream::load`]).
struct Loaded {
    train: TrajectoryTable,
    val: TrajectoryTable,
    joined: usize,
}

/// What the first pass found, for the user.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamSummary {
    /// Tables listed.
    pub tables: usize,
    /// Groups of tables read together.
    pub groups: usize,
    /// Rows of every table.
    pub rows: usize,
    /// Largest group, rows.
    pub largest_group_rows: usize,
    /// Training tracks (after `labeled_fraction`).
    pub train_tracks: usize,
    /// Training scenes per epoch.
    pub train_scenes: usize,
    /// Training targets per epoch.
    pub train_targets: usize,
    /// Validation scenes.
    pub val_scenes: usize,
    /// Validation targets.
    pub val_targets: usize,
    /// Pieces of tracks split over several tables that were joined.
    pub joined_pieces: usize,
    /// Median interval between consecutive states of the training tracks (over at most
    /// [`STEP_SAMPLES`] intervals, the first met), ns; `None` without two states in a track.
    pub state_step_ns: Option<i64>,
}

/// Most state intervals [`StreamSummary::state_step_ns`] is taken over.
pub const STEP_SAMPLES: usize = 100_000;

/// A dataset streamed table by table for [`crate::train::train_on`].
pub struct DatasetStream {
    groups: Vec<Group>,
    sample: SampleConfig,
    /// The logs that split validation from training (empty with `val_roots`).
    val_logs: BTreeSet<String>,
    /// The logs validated on, for the user.
    val_log_names: Vec<String>,
    keep: Option<Vec<TrackKey>>,
    options: StreamOptions,
    anchors: AnchorSamples,
    summary: StreamSummary,
}

impl DatasetStream {
    /// Lists the tables of `roots` (each any layout [`ppt_dataset::read_dataset_tree`] reads)
    /// and makes the first pass. `sample` cuts the training scenes (its stride included);
    /// validation scenes as evaluation cuts them ([`SampleConfig::for_evaluation`]).
    pub fn open(
        roots: &[std::path::PathBuf],
        sample: &SampleConfig,
        options: StreamOptions,
    ) -> Result<Self, ForecastError> {
        let mut tables = Vec::new();
        for root in roots {
            tables.extend(list_dataset_tables(root)?.0);
        }
        let n_train_tables = tables.len();
        for root in &options.val_roots {
            tables.extend(list_dataset_tables(root)?.0);
        }
        let roles = !options.val_roots.is_empty();
        // Pass 1a: logs, rows and (for a subset) the track keys of every table.
        let mut table_logs: Vec<BTreeSet<String>> = Vec::with_capacity(tables.len());
        let mut table_rows = Vec::with_capacity(tables.len());
        let mut keys: Vec<TrackKey> = Vec::new();
        for (i, t) in tables.iter().enumerate() {
            let table = t.read()?;
            table_logs.push(table.tracks.iter().map(|x| x.log.clone()).collect());
            table_rows.push(table.num_rows());
            if options.labeled_fraction < 1.0 && i < n_train_tables {
                keys.extend(
                    table
                        .tracks
                        .iter()
                        .map(|x| (x.source.clone(), x.log.clone(), x.track_id)),
                );
            }
        }
        let all_logs: BTreeSet<&String> = table_logs.iter().flatten().collect();
        let val_logs: BTreeSet<String> = match &options.val_logs {
            _ if roles => BTreeSet::new(),
            Some(v) => v.iter().cloned().collect(),
            None => pick_val_log_names(
                all_logs.iter().map(|s| s.to_string()).collect(),
                0.2,
                options.seed,
            )
            .into_iter()
            .collect(),
        };
        let keep = (options.labeled_fraction < 1.0).then(|| {
            keys.retain(|k| !val_logs.contains(&k.1));
            kept_track_keys(keys, options.labeled_fraction, options.seed)
        });
        let groups = if roles {
            let (tt, vt) = tables.split_at(n_train_tables);
            let (tl, vl) = table_logs.split_at(n_train_tables);
            let (tr, vr) = table_rows.split_at(n_train_tables);
            let mut g = group_tables(tt, tl, tr, &val_logs, Some(false));
            g.extend(group_tables(vt, vl, vr, &val_logs, Some(true)));
            g
        } else {
            group_tables(&tables, &table_logs, &table_rows, &val_logs, None)
        };
        let val_log_names: Vec<String> = if roles {
            let names: BTreeSet<&String> = table_logs[n_train_tables..].iter().flatten().collect();
            names.into_iter().cloned().collect()
        } else {
            val_logs.iter().cloned().collect()
        };
        let mut stream = Self {
            summary: StreamSummary {
                tables: tables.len(),
                groups: groups.len(),
                rows: table_rows.iter().sum(),
                largest_group_rows: groups.iter().map(|g| g.rows).max().unwrap_or(0),
                ..Default::default()
            },
            groups,
            sample: *sample,
            val_logs,
            val_log_names,
            keep,
            anchors: AnchorSamples::new(sample, options.seed),
            options,
        };
        // Pass 1b: scene and target counts, the anchors' residuals, the tracks' rate.
        let mut steps: Vec<i64> = Vec::new();
        for g in 0..stream.groups.len() {
            let Loaded { train, val, joined } = stream.load(&[g])?;
            stream.summary.joined_pieces += joined;
            stream.summary.train_tracks += train.tracks.len();
            for t in &train.tracks {
                let room = STEP_SAMPLES.saturating_sub(steps.len());
                steps.extend(
                    t.states
                        .windows(2)
                        .filter_map(|w| match w {
                            [a, b] if b.stamp_ns > a.stamp_ns => Some(b.stamp_ns - a.stamp_ns),
                            _ => None,
                        })
                        .take(room),
                );
            }
            let cutter = SceneCutter::new(&train, &stream.sample);
            for (log, t0) in cutter.candidates() {
                if let Some(scene) = cutter.cut(log, t0) {
                    stream.summary.train_scenes += 1;
                    stream.summary.train_targets += scene.num_targets();
                    stream.anchors.add(&scene);
                }
            }
            let val_sample = stream.val_sample();
            let cutter = SceneCutter::new(&val, &val_sample);
            for (log, t0) in cutter.candidates() {
                if let Some(scene) = cutter.cut(log, t0) {
                    stream.summary.val_scenes += 1;
                    stream.summary.val_targets += scene.num_targets();
                }
            }
        }
        steps.sort_unstable();
        stream.summary.state_step_ns = steps.get(steps.len() / 2).copied();
        Ok(stream)
    }

    /// What the first pass found.
    pub fn summary(&self) -> &StreamSummary {
        &self.summary
    }

    /// The validation logs (with `val_roots`: the logs of those tables).
    pub fn val_logs(&self) -> Vec<String> {
        self.val_log_names.clone()
    }

    fn val_sample(&self) -> SampleConfig {
        self.sample.for_evaluation()
    }

    /// The (train, validation) tracks of some groups, pieces of split tracks joined and the
    /// training subset applied.
    fn load(&self, groups: &[usize]) -> Result<Loaded, ForecastError> {
        let (mut val, mut train) = (Vec::new(), Vec::new());
        let mut joined = 0;
        for &g in groups {
            let Some(group) = self.groups.get(g) else {
                continue;
            };
            let mut table = TrajectoryTable::default();
            for t in &group.tables {
                table.extend(t.read()?);
            }
            joined += table.merge_split_tracks();
            let (v, t): (Vec<_>, Vec<_>) =
                table.tracks.into_iter().partition(|t| match group.role {
                    Some(is_val) => is_val,
                    None => self.val_logs.contains(&t.log),
                });
            val.extend(v);
            train.extend(t);
        }
        let train = match &self.keep {
            Some(keep) => train
                .into_iter()
                .filter(|t| {
                    keep.binary_search(&(t.source.clone(), t.log.clone(), t.track_id))
                        .is_ok()
                })
                .collect(),
            None => train,
        };
        Ok(Loaded {
            train: TrajectoryTable { tracks: train },
            val: TrajectoryTable { tracks: val },
            joined,
        })
    }

    /// Consecutive runs of `order` of at most `window_rows` rows each (at least one group).
    fn windows(&self, order: &[usize]) -> Vec<Vec<usize>> {
        let mut out: Vec<Vec<usize>> = Vec::new();
        let mut rows = 0;
        for &g in order {
            let r = self.groups.get(g).map_or(0, |x| x.rows);
            match out.last_mut() {
                Some(w) if rows + r <= self.options.window_rows => {
                    w.push(g);
                    rows += r;
                }
                _ => {
                    out.push(vec![g]);
                    rows = r;
                }
            }
        }
        out
    }
}

/// Groups tables that share a log (union-find over logs), in the order of their first table.
fn group_tables(
    tables: &[TableRef],
    logs: &[BTreeSet<String>],
    rows: &[usize],
    val_logs: &BTreeSet<String>,
    role: Option<bool>,
) -> Vec<Group> {
    let mut parent: Vec<usize> = (0..tables.len()).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while let Some(&p) = parent.get(i) {
            if p == i {
                break;
            }
            let gp = parent.get(p).copied().unwrap_or(p);
            if let Some(slot) = parent.get_mut(i) {
                *slot = gp;
            }
            i = p;
        }
        i
    }
    let mut owner: BTreeMap<&String, usize> = BTreeMap::new();
    for (i, set) in logs.iter().enumerate() {
        for log in set {
            match owner.get(log) {
                Some(&j) => {
                    let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                    let (lo, hi) = (a.min(b), a.max(b));
                    if let Some(slot) = parent.get_mut(hi) {
                        *slot = lo;
                    }
                }
                None => {
                    owner.insert(log, i);
                }
            }
        }
    }
    let mut index: BTreeMap<usize, usize> = BTreeMap::new();
    let mut groups: Vec<Group> = Vec::new();
    for (i, t) in tables.iter().enumerate() {
        let root = find(&mut parent, i);
        let g = *index.entry(root).or_insert_with(|| {
            groups.push(Group {
                tables: Vec::new(),
                rows: 0,
                has_val: role == Some(true),
                has_train: role == Some(false),
                role,
            });
            groups.len() - 1
        });
        if let Some(group) = groups.get_mut(g) {
            group.tables.push(t.clone());
            group.rows += rows.get(i).copied().unwrap_or(0);
            if role.is_none() {
                for log in logs.get(i).into_iter().flatten() {
                    if val_logs.contains(log) {
                        group.has_val = true;
                    } else {
                        group.has_train = true;
                    }
                }
            }
        }
    }
    groups
}

impl TrainData for DatasetStream {
    fn train_scenes(&self) -> usize {
        self.summary.train_scenes
    }

    fn train_targets(&self) -> usize {
        self.summary.train_targets
    }

    fn fit_anchors(&mut self, modes: usize, seed: u64) -> Result<Anchors, ForecastError> {
        Ok(self.anchors.fit(modes, seed))
    }

    fn epoch(
        &mut self,
        epoch: usize,
        rng: &mut ChaCha8Rng,
        batch: usize,
        step: &mut BatchStep<'_>,
    ) -> Result<(), ForecastError> {
        let mut order: Vec<usize> = (0..self.groups.len())
            .filter(|&g| self.groups.get(g).is_some_and(|x| x.has_train))
            .collect();
        // The group order has its own generator, so that one window draws from `rng` exactly
        // what the in-memory trainer draws.
        let mut group_rng =
            ChaCha8Rng::seed_from_u64(self.options.seed ^ 0x9e37_79b9 ^ ((epoch as u64) << 32));
        order.shuffle(&mut group_rng);
        for window in self.windows(&order) {
            let train = self.load(&window)?.train;
            let cutter = SceneCutter::new(&train, &self.sample);
            let scenes: Vec<(usize, i64, usize)> = cutter
                .candidates()
                .filter_map(|(log, t0)| cutter.cut(log, t0).map(|s| (log, t0, s.agents.len())))
                .collect();
            let mut idx: Vec<usize> = (0..scenes.len()).collect();
            idx.shuffle(rng);
            let batches = size_bucketed(&idx, |i| scenes.get(i).map_or(0, |s| s.2), batch, rng);
            for b in &batches {
                let cut: Vec<Scene> = b
                    .iter()
                    .filter_map(|&i| scenes.get(i))
                    .filter_map(|&(log, t0, _)| cutter.cut(log, t0))
                    .collect();
                let refs: Vec<&Scene> = cut.iter().collect();
                step(&refs, rng)?;
            }
        }
        Ok(())
    }

    fn validate(&mut self, forecaster: &dyn Forecaster) -> Result<MetricsReport, ForecastError> {
        let order: Vec<usize> = (0..self.groups.len())
            .filter(|&g| self.groups.get(g).is_some_and(|x| x.has_val))
            .collect();
        let sample = self.val_sample();
        let mut evaluator = Evaluator::default();
        for window in self.windows(&order) {
            let val = self.load(&window)?.val;
            let cutter = SceneCutter::new(&val, &sample);
            let mut chunk = Vec::with_capacity(VAL_CHUNK);
            for (log, t0) in cutter.candidates() {
                if let Some(scene) = cutter.cut(log, t0) {
                    chunk.push(scene);
                }
                if chunk.len() == VAL_CHUNK {
                    evaluator.add(forecaster, &chunk)?;
                    chunk.clear();
                }
            }
            if !chunk.is_empty() {
                evaluator.add(forecaster, &chunk)?;
            }
        }
        Ok(evaluator.report())
    }
}
