//! `ppt bench fuzz`: a structured random-input driver for every decoder that takes outside bytes
//! (#16), on the stable toolchain. Each target mutates valid seed inputs (bit flips, byte sets,
//! truncation, insertion, deletion, splicing with other seeds, length fields set to huge values,
//! numbers replaced by extreme ones) or draws pure random bytes, and feeds them to the project's
//! real public decoder inside `catch_unwind`. A panic, or a call slower than `--slow-ms`, is a
//! failure: the input is written to `--crashes DIR` (with the panic message and backtrace
//! beside it) and can be run again with `--replay FILE`. A call that never returns is caught by
//! a watchdog, which saves the input and ends the process.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;
use ppt_msgs::RosMessage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Arguments of `ppt bench fuzz`.
#[derive(Args)]
pub struct BenchFuzzArgs {
    /// Targets to run, comma-separated (default: all): cdr, mcap, metadata, kitti, table, toml,
    /// model.
    #[arg(long, value_delimiter = ',')]
    targets: Vec<String>,
    /// Seconds per target.
    #[arg(long, default_value_t = 10.0, conflicts_with = "inputs")]
    seconds: f64,
    /// Inputs per target instead of a time (the seeds count; every seed runs even beyond it).
    #[arg(long)]
    inputs: Option<u64>,
    /// Seed of the input generator.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for failing inputs (default: a new folder under the temp dir, printed).
    #[arg(long)]
    crashes: Option<PathBuf>,
    /// A call slower than this many milliseconds counts as a hang.
    #[arg(long, default_value_t = 1000)]
    slow_ms: u64,
    /// Runs one saved input (`TARGET.VARIANT.N.bin`, as written to the crashes folder) and
    /// prints what the decoder did, instead of fuzzing.
    #[arg(long)]
    replay: Option<PathBuf>,
}

/// Every target, in the order they run.
pub const TARGETS: [&str; 7] = ["cdr", "mcap", "metadata", "kitti", "table", "toml", "model"];

/// What one decoder call did with an input: `Ok` accepted it, `Err` rejected it (with the error).
pub type Decoded = Result<(), String>;

/// A target's decoder: decodes an input as the variant of the given index.
pub type DecodeFn = Box<dyn FnMut(usize, &[u8]) -> Decoded>;

/// One kind of input of a target (a message type, a file kind) with its valid seeds.
pub struct Variant {
    /// Name, used in file names of saved inputs (`/` and `.` are replaced).
    pub name: String,
    /// Valid inputs the mutations start from.
    pub seeds: Vec<Vec<u8>>,
}

/// A fuzz target: its variants and the function that decodes an input of a variant.
pub struct Target {
    /// Name as given to `--targets`.
    pub name: &'static str,
    /// Input kinds.
    pub variants: Vec<Variant>,
    /// Decodes `input` as variant `variant` (an index into `variants`).
    pub decode: DecodeFn,
}

/// Counts of one target's run.
#[derive(Debug, Clone, Default)]
pub struct Stats {
    /// Inputs tried.
    pub inputs: u64,
    /// Inputs the decoder returned `Ok` for.
    pub accepted: u64,
    /// Inputs the decoder returned an error for.
    pub rejected: u64,
    /// Panics and calls slower than the limit.
    pub failures: u64,
    /// Wall time of the run.
    pub seconds: f64,
    /// Files written for the failures.
    pub saved: Vec<PathBuf>,
}

impl BenchFuzzArgs {
    /// Runs the chosen targets and prints a table; an error when any target had a failure.
    pub fn run(self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds > 0.0,
            "--seconds must be a positive number"
        );
        let names: Vec<String> = if self.targets.is_empty() {
            TARGETS.iter().map(|s| s.to_string()).collect()
        } else {
            self.targets.clone()
        };
        for name in &names {
            if !TARGETS.contains(&name.as_str()) {
                bail!(
                    "unknown fuzz target {name:?} (known: {})",
                    TARGETS.join(", ")
                );
            }
        }
        let work = WorkDir::new()?;
        if let Some(file) = &self.replay {
            return replay(file, &work);
        }
        let crashes = match &self.crashes {
            Some(dir) => dir.clone(),
            None => std::env::temp_dir().join(format!("ppt-fuzz-crashes-{}", std::process::id())),
        };
        let limits = Limits {
            slow: Duration::from_millis(self.slow_ms.max(1)),
            hard: Duration::from_millis(self.slow_ms.max(1)).saturating_mul(20),
        };
        let watchdog = Watchdog::start(crashes.clone(), limits.hard);
        println!("| target | variants | inputs | accepted | rejected | failures | inputs/s |");
        println!("|---|---|---|---|---|---|---|");
        let mut failures = 0;
        let mut saved = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let dir = work.path.join(name);
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let mut target = build_target(name, &dir)?;
            let seed = self.seed.wrapping_add(i as u64);
            let budget = match self.inputs {
                Some(n) => Budget::Inputs(n),
                None => Budget::Time(Duration::from_secs_f64(self.seconds)),
            };
            let stats = fuzz(
                &mut target,
                budget,
                seed,
                &crashes,
                limits.slow,
                Some(&watchdog),
            )?;
            println!(
                "| {} | {} | {} | {} | {} | {} | {:.0} |",
                name,
                target.variants.len(),
                stats.inputs,
                stats.accepted,
                stats.rejected,
                stats.failures,
                stats.inputs as f64 / stats.seconds.max(1e-9)
            );
            failures += stats.failures;
            saved.extend(stats.saved);
            drop(target);
            // Each target's files go as soon as it is done (the disk may be small).
            let _ = std::fs::remove_dir_all(&dir);
        }
        if failures > 0 {
            for path in &saved {
                eprintln!("failing input: {}", path.display());
            }
            bail!(
                "{failures} failing inputs, saved in {} (run one again with `ppt bench fuzz \
                 --replay FILE`)",
                crashes.display()
            );
        }
        Ok(())
    }
}

/// Time limits of one decoder call.
struct Limits {
    /// A call that returns after this long is a failure.
    slow: Duration,
    /// A call still running after this long ends the process (its input saved first).
    hard: Duration,
}

/// A per-run folder for the files the bag decoders read (the other targets decode in memory),
/// removed on drop.
struct WorkDir {
    path: PathBuf,
}

impl WorkDir {
    /// Under `/dev/shm` where it exists, otherwise under the temp dir: rewriting a file of a
    /// disk file system costs a block write each time (ext4 flushes a truncated file), 13 times
    /// the decoding itself.
    fn new() -> anyhow::Result<Self> {
        let name = format!("ppt-fuzz-{}", std::process::id());
        let shm = Path::new("/dev/shm");
        let base = if shm.is_dir() && std::env::var_os("TMPDIR").is_none() {
            shm.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        let path = base.join(name);
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self { path })
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// The call in progress, for the watchdog.
#[derive(Default)]
struct Current {
    started: Option<Instant>,
    target: String,
    variant: String,
    input: Vec<u8>,
}

/// A thread that saves the input of a call running past the hard limit and ends the process:
/// a decoder in an endless loop never returns to the driver.
pub struct Watchdog {
    current: Arc<Mutex<Current>>,
}

impl Watchdog {
    fn start(crashes: PathBuf, hard: Duration) -> Self {
        let current = Arc::new(Mutex::new(Current::default()));
        let shared = Arc::clone(&current);
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(100));
            let Ok(cur) = shared.lock() else { return };
            if let Some(started) = cur.started {
                if started.elapsed() > hard {
                    let reason = format!(
                        "hang: the call has not returned after {:.1} s",
                        started.elapsed().as_secs_f64()
                    );
                    let saved =
                        save_failure(&crashes, &cur.target, &cur.variant, &cur.input, &reason);
                    match saved {
                        Ok(path) => eprintln!("{reason}; input saved as {}", path.display()),
                        Err(e) => eprintln!("{reason}; the input could not be saved: {e:#}"),
                    }
                    std::process::exit(2);
                }
            }
        });
        Self { current }
    }

    fn enter(&self, target: &str, variant: &str, input: &[u8]) {
        if let Ok(mut cur) = self.current.lock() {
            cur.target.clear();
            cur.target.push_str(target);
            cur.variant.clear();
            cur.variant.push_str(variant);
            cur.input.clear();
            cur.input.extend_from_slice(input);
            cur.started = Some(Instant::now());
        }
    }

    fn leave(&self) {
        if let Ok(mut cur) = self.current.lock() {
            cur.started = None;
        }
    }
}

thread_local! {
    /// Set while this thread runs a decoder under [`run_one`]: its panics are recorded in
    /// [`LAST_PANIC`] instead of printed.
    static FUZZING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// The message and backtrace of this thread's last panic while [`FUZZING`].
    static LAST_PANIC: std::cell::RefCell<Option<(String, std::backtrace::Backtrace)>> =
        const { std::cell::RefCell::new(None) };
}

/// Installs, once per process, a panic hook that records the panics of fuzzing threads (they
/// are expected and counted, not printed) and hands every other panic to the previous hook.
fn quiet_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if FUZZING.with(std::cell::Cell::get) {
                // Frames only: symbols are resolved when the input is saved, as resolving
                // them takes far longer than a decoder call.
                let trace = std::backtrace::Backtrace::force_capture();
                LAST_PANIC.with(|l| *l.borrow_mut() = Some((info.to_string(), trace)));
            } else {
                previous(info);
            }
        }));
    });
}

/// How one input went.
enum Outcome {
    Accepted,
    Rejected,
    /// Why, and where it panicked (symbols resolved only when the input is saved).
    Failed(String, Option<std::backtrace::Backtrace>),
}

/// Runs `input` through the target with panics caught and the time measured.
fn run_one(
    target: &mut Target,
    variant: usize,
    input: &[u8],
    slow: Duration,
    watchdog: Option<&Watchdog>,
) -> Outcome {
    let vname = target
        .variants
        .get(variant)
        .map(|v| v.name.as_str())
        .unwrap_or("?");
    if let Some(w) = watchdog {
        w.enter(target.name, vname, input);
    }
    let start = Instant::now();
    let decode = &mut target.decode;
    // Logging stays off inside the call: damaged bags warn on every input.
    let result =
        tracing::subscriber::with_default(tracing::subscriber::NoSubscriber::default(), || {
            FUZZING.with(|f| f.set(true));
            let result = catch_unwind(AssertUnwindSafe(|| decode(variant, input)));
            FUZZING.with(|f| f.set(false));
            result
        });
    let took = start.elapsed();
    if let Some(w) = watchdog {
        w.leave();
    }
    match result {
        Err(_) => {
            let (text, trace) = LAST_PANIC
                .with(|l| l.borrow_mut().take())
                .map_or(("(no message)".into(), None), |(m, t)| (m, Some(t)));
            Outcome::Failed(format!("panic: {text}"), trace)
        }
        Ok(_) if took > slow => Outcome::Failed(
            format!(
                "hang: one call took {:.3} s (limit {:.3} s)",
                took.as_secs_f64(),
                slow.as_secs_f64()
            ),
            None,
        ),
        Ok(Ok(())) => Outcome::Accepted,
        Ok(Err(_)) => Outcome::Rejected,
    }
}

/// How long a target runs.
#[derive(Debug, Clone, Copy)]
pub enum Budget {
    /// For this long.
    Time(Duration),
    /// Until this many inputs were tried.
    Inputs(u64),
}

impl Budget {
    /// Whether a run that started at `start` and tried `inputs` may go on.
    fn left(self, start: Instant, inputs: u64) -> bool {
        match self {
            Self::Time(t) => start.elapsed() < t,
            Self::Inputs(n) => inputs < n,
        }
    }
}

/// Fuzzes `target` for `budget`: every seed once as it is, then mutated and random inputs.
/// Failing inputs are written to `crashes` (created when the first one is found).
pub fn fuzz(
    target: &mut Target,
    budget: Budget,
    seed: u64,
    crashes: &Path,
    slow: Duration,
    watchdog: Option<&Watchdog>,
) -> anyhow::Result<Stats> {
    anyhow::ensure!(
        target.variants.iter().any(|v| !v.seeds.is_empty()),
        "fuzz target {} has no seeds",
        target.name
    );
    quiet_panics();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut stats = Stats::default();
    // Accepted mutants, per variant: later mutations start from them too, to go deeper than one
    // step from a seed.
    let mut corpus: Vec<Vec<Vec<u8>>> = target.variants.iter().map(|_| Vec::new()).collect();
    let start = Instant::now();
    let mut first: Vec<(usize, Vec<u8>)> = target
        .variants
        .iter()
        .enumerate()
        .flat_map(|(i, v)| v.seeds.iter().map(move |s| (i, s.clone())))
        .collect();
    first.reverse();
    let seeds_owned: Vec<Vec<u8>> = target
        .variants
        .iter()
        .flat_map(|v| v.seeds.iter().cloned())
        .collect();
    let all_seeds: Vec<&[u8]> = seeds_owned.iter().map(Vec::as_slice).collect();
    while budget.left(start, stats.inputs) || !first.is_empty() {
        let (variant, input) = match first.pop() {
            Some(seeded) => seeded,
            None => {
                let variant = pick_variant(&mut rng, &target.variants);
                let input = if rng.random_bool(0.03) {
                    random_bytes(&mut rng)
                } else {
                    let pool = &corpus[variant];
                    let base: &[u8] = if !pool.is_empty() && rng.random_bool(0.3) {
                        &pool[rng.random_range(0..pool.len())]
                    } else {
                        let seeds = &target.variants[variant].seeds;
                        &seeds[rng.random_range(0..seeds.len())]
                    };
                    let mut input = base.to_vec();
                    mutate(&mut rng, &mut input, &all_seeds);
                    input
                };
                (variant, input)
            }
        };
        stats.inputs += 1;
        match run_one(target, variant, &input, slow, watchdog) {
            Outcome::Accepted => {
                stats.accepted += 1;
                let pool = &mut corpus[variant];
                if pool.len() < 256 {
                    pool.push(input);
                } else {
                    let i = rng.random_range(0..pool.len());
                    pool[i] = input;
                }
            }
            Outcome::Rejected => stats.rejected += 1,
            Outcome::Failed(reason, trace) => {
                stats.failures += 1;
                let vname = &target.variants[variant].name;
                // A panicking input is usually found many times over: keep the first 20.
                if stats.saved.len() < 20 {
                    let reason = match trace {
                        Some(t) => format!("{reason}\nbacktrace:\n{t}"),
                        None => reason,
                    };
                    let path = save_failure(crashes, target.name, vname, &input, &reason)?;
                    stats.saved.push(path);
                }
            }
        }
    }
    stats.seconds = start.elapsed().as_secs_f64();
    Ok(stats)
}

/// A variant with seeds, uniformly.
fn pick_variant(rng: &mut ChaCha8Rng, variants: &[Variant]) -> usize {
    loop {
        let i = rng.random_range(0..variants.len());
        if !variants[i].seeds.is_empty() {
            return i;
        }
    }
}

fn random_bytes(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let n = rng.random_range(0..512);
    (0..n).map(|_| rng.random::<u8>()).collect()
}

/// Tokens the text mutations insert: numbers at and past the edges of every type, separators.
const TOKENS: &[&[u8]] = &[
    b"NaN",
    b"nan",
    b"inf",
    b"-inf",
    b"1e308",
    b"1e309",
    b"-1e308",
    b"5e-324",
    b"-1",
    b"0",
    b"-0",
    b"1000000000",
    b"4294967295",
    b"4294967296",
    b"9223372036854775807",
    b"18446744073709551615",
    b"18446744073709551616",
    b"99999999999999999999999999",
    b"\n",
    b"\r\n",
    b",",
    b" ",
    b"\t",
    b"#",
    b"\"",
    b"'",
    b"[",
    b"]",
    b"[[",
    b"{",
    b"}",
    b"=",
    b":",
    b"- ",
    b"&a",
    b"*a",
    b"!!binary",
    b"\xef\xbb\xbf",
    b"\xc3\xa9",
    b"\x00",
];

/// Values the length-field mutation writes.
const HUGE: [u64; 8] = [
    u64::MAX,
    u32::MAX as u64,
    i32::MAX as u64,
    0x8000_0000,
    0xffff,
    0x1_0000_0000,
    i64::MAX as u64,
    0,
];

/// Applies one to four random mutations to `input`; `others` are the seeds to splice from.
fn mutate(rng: &mut ChaCha8Rng, input: &mut Vec<u8>, others: &[&[u8]]) {
    let n = 1 + rng.random_range(0..4u32).min(rng.random_range(0..4u32));
    for _ in 0..n {
        mutate_once(rng, input, others);
    }
    // Inputs never grow past 1 MiB: the decoders' cost, not the file size, is under test.
    input.truncate(1 << 20);
}

fn mutate_once(rng: &mut ChaCha8Rng, input: &mut Vec<u8>, others: &[&[u8]]) {
    let len = input.len();
    let pos = |rng: &mut ChaCha8Rng, len: usize| {
        if len == 0 {
            0
        } else {
            rng.random_range(0..len)
        }
    };
    match rng.random_range(0..10u32) {
        // Bit flip.
        0 if len > 0 => {
            let i = pos(rng, len);
            input[i] ^= 1 << rng.random_range(0..8);
        }
        // Byte set, to an edge value or a random one.
        1 if len > 0 => {
            let i = pos(rng, len);
            input[i] = match rng.random_range(0..6) {
                0 => 0,
                1 => 0xff,
                2 => 0x7f,
                3 => 0x80,
                _ => rng.random(),
            };
        }
        // Truncation.
        2 => {
            let at = rng.random_range(0..=len);
            input.truncate(at);
        }
        // Insertion of random bytes or a token.
        3 => {
            let at = rng.random_range(0..=len);
            let bytes: Vec<u8> = if rng.random_bool(0.5) {
                TOKENS[rng.random_range(0..TOKENS.len())].to_vec()
            } else {
                (0..rng.random_range(1..16)).map(|_| rng.random()).collect()
            };
            input.splice(at..at, bytes);
        }
        // Deletion of a range.
        4 if len > 0 => {
            let a = pos(rng, len);
            let b = (a + rng.random_range(1..=64)).min(len);
            input.drain(a..b);
        }
        // Splice: a piece of another seed replaces a piece of this input.
        5 if !others.is_empty() => {
            let other = others[rng.random_range(0..others.len())];
            if !other.is_empty() {
                let a = pos(rng, other.len());
                let b = (a + rng.random_range(1..=256)).min(other.len());
                let at = rng.random_range(0..=len);
                let end = (at + rng.random_range(0..=256)).min(len);
                input.splice(at..end, other[a..b].iter().copied());
            }
        }
        // A length field set to a huge value: 4 or 8 little- or big-endian bytes, often at an
        // aligned offset, where CDR and MCAP keep their lengths.
        6 if len >= 4 => {
            let value = HUGE[rng.random_range(0..HUGE.len())];
            let wide = rng.random_bool(0.5) && len >= 8;
            let width = if wide { 8 } else { 4 };
            let mut at = rng.random_range(0..=len - width);
            if rng.random_bool(0.7) {
                at -= at % 4;
            }
            let bytes = if rng.random_bool(0.8) {
                value.to_le_bytes()
            } else {
                value.to_be_bytes()
            };
            let bytes = if wide {
                &bytes[..]
            } else if rng.random_bool(0.8) {
                &bytes[..4]
            } else {
                &bytes[4..]
            };
            input[at..at + width].copy_from_slice(bytes);
        }
        // A block copied elsewhere (repeated lines, records).
        7 if len > 0 => {
            let a = pos(rng, len);
            let b = (a + rng.random_range(1..=512)).min(len);
            let block = input[a..b].to_vec();
            let at = rng.random_range(0..=len);
            input.splice(at..at, block);
        }
        // A number in text replaced by an extreme one.
        8 if len > 0 => {
            let start = pos(rng, len);
            if let Some(off) = input[start..].iter().position(u8::is_ascii_digit) {
                let a = start + off;
                let b = a + input[a..]
                    .iter()
                    .take_while(|c| c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'-' | b'+'))
                    .count();
                let token = TOKENS[rng.random_range(0..18)];
                input.splice(a..b, token.iter().copied());
            }
        }
        // A random byte inserted or overwritten with an ASCII character.
        _ => {
            let c = rng.random_range(0x20..0x7f);
            if len > 0 && rng.random_bool(0.5) {
                let i = pos(rng, len);
                input[i] = c;
            } else {
                let at = rng.random_range(0..=len);
                input.insert(at, c);
            }
        }
    }
}

/// File-name form of a variant name.
fn slug(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes a failing input as `DIR/TARGET.VARIANT.N.bin` and its reason beside it (`.txt`).
fn save_failure(
    dir: &Path,
    target: &str,
    variant: &str,
    input: &[u8],
    reason: &str,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let stem = format!("{target}.{}", slug(variant));
    let mut n = 0;
    let path = loop {
        let path = dir.join(format!("{stem}.{n}.bin"));
        if !path.exists() {
            break path;
        }
        n += 1;
    };
    std::fs::write(&path, input).with_context(|| format!("writing {}", path.display()))?;
    let note = path.with_extension("txt");
    std::fs::write(&note, format!("{reason}\n"))
        .with_context(|| format!("writing {}", note.display()))?;
    Ok(path)
}

/// Runs one saved input again, with panics printed as usual.
fn replay(file: &Path, work: &WorkDir) -> anyhow::Result<()> {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut parts = name.split('.');
    let (Some(tname), Some(vslug)) = (parts.next(), parts.next()) else {
        bail!("{} is not named TARGET.VARIANT.N.bin", file.display());
    };
    if !TARGETS.contains(&tname) {
        bail!("{}: unknown target {tname:?}", file.display());
    }
    let input = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let dir = work.path.join(tname);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut target = build_target(tname, &dir)?;
    let Some(variant) = target.variants.iter().position(|v| slug(&v.name) == vslug) else {
        bail!(
            "{}: target {tname} has no variant {vslug:?}",
            file.display()
        );
    };
    let start = Instant::now();
    let result = (target.decode)(variant, &input);
    let took = start.elapsed().as_secs_f64();
    match result {
        Ok(()) => println!("{tname} {vslug}: accepted in {took:.3} s"),
        Err(e) => println!("{tname} {vslug}: rejected in {took:.3} s: {e}"),
    }
    Ok(())
}

/// Builds the target `name`; its decoders keep their files in `dir`.
pub fn build_target(name: &str, dir: &Path) -> anyhow::Result<Target> {
    match name {
        "cdr" => Ok(cdr_target()),
        "mcap" => mcap_target(dir),
        "metadata" => metadata_target(dir),
        "kitti" => Ok(kitti_target()),
        "table" => Ok(table_target()),
        "toml" => Ok(toml_target()),
        "model" => model_target(),
        other => bail!("unknown fuzz target {other:?}"),
    }
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// A decoder of one message type: decodes, and checks that what it decoded encodes to bytes
/// that decode to the same encoding (a decoder accepting what the encoder cannot write back is
/// a failure).
type CdrDecode = fn(&[u8]) -> Decoded;

fn cdr_roundtrip<T: RosMessage>(bytes: &[u8]) -> Decoded {
    // The time-shifting walk (`ppt play --loop`) sees the same input: it must never panic, and
    // it must accept whatever the decoder accepts, changing nothing for a zero shift.
    let mut walked = bytes.to_vec();
    let walk = ppt_msgs::retime::shift_times(&T::INFO, &mut walked, 0);
    let value: T = ppt_msgs::cdr::from_bytes(bytes).map_err(err)?;
    if let Err(e) = walk {
        panic!(
            "{}: decoded, but the time walk refused it: {e}",
            T::ROS_TYPE
        );
    }
    assert!(
        walked == bytes,
        "{}: a zero time shift changed bytes",
        T::ROS_TYPE
    );
    let again = ppt_msgs::cdr::to_bytes(&value)
        .unwrap_or_else(|e| panic!("{}: a decoded value does not encode: {e}", T::ROS_TYPE));
    let back: T = ppt_msgs::cdr::from_bytes(&again)
        .unwrap_or_else(|e| panic!("{}: an encoded value does not decode: {e}", T::ROS_TYPE));
    let twice = ppt_msgs::cdr::to_bytes(&back)
        .unwrap_or_else(|e| panic!("{}: a decoded value does not encode: {e}", T::ROS_TYPE));
    assert!(
        twice == again,
        "{}: encode(decode(encode(x))) differs from encode(x)",
        T::ROS_TYPE
    );
    Ok(())
}

/// `cdr`: every message type through `ppt_msgs::cdr::from_bytes`, seeds the encoding of its
/// `Default` value (and of a value with one element in its sequences, where the mutations make
/// it).
fn cdr_target() -> Target {
    let mut variants = Vec::new();
    let mut decoders: Vec<CdrDecode> = Vec::new();
    macro_rules! add {
        ($t:ty) => {{
            let seeds = ppt_msgs::cdr::to_bytes(&<$t>::default())
                .into_iter()
                .collect();
            variants.push(Variant {
                name: <$t as RosMessage>::ROS_TYPE.to_string(),
                seeds,
            });
            decoders.push(cdr_roundtrip::<$t>);
        }};
    }
    ppt_msgs::for_each_message!(add);
    Target {
        name: "cdr",
        variants,
        decode: Box::new(move |v, bytes| decoders.get(v).map_or(Ok(()), |d| d(bytes))),
    }
}

/// Reads everything a command reads from a bag: its info (as printed), topics, problems and
/// every message.
fn read_bag(path: &Path) -> Decoded {
    let reader = ppt_rosbag::BagReader::open(path).map_err(err)?;
    let info = reader.info();
    let _ = info.to_string();
    let _ = reader.topics();
    let _ = reader.problems();
    let _ = reader.files();
    let mut bad = None;
    for (n, message) in reader.messages(&[]).enumerate() {
        if n > 1_000_000 {
            panic!("more than a million messages from a small file");
        }
        if let Err(e) = message {
            bad.get_or_insert(e.to_string());
        }
    }
    match bad {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A small bag of two topics over several chunks, written with `BagWriter` into `dir/name`.
fn write_seed_bag(
    dir: &Path,
    name: &str,
    compression: ppt_rosbag::ChunkCompression,
) -> anyhow::Result<PathBuf> {
    use ppt_msgs::geometry_msgs::Point;
    use ppt_rosbag::{BagWriter, TopicInfo, WriterOptions};
    let bag = dir.join(name);
    let _ = std::fs::remove_dir_all(&bag);
    let options = WriterOptions {
        compression,
        chunk_size: 200,
        max_chunk_interval: None,
        ..WriterOptions::default()
    };
    let mut writer = BagWriter::create(&bag, options)?;
    let point = writer.add_topic(&TopicInfo::new("/p", Point::ROS_TYPE, Point::definition()))?;
    type Stamp = ppt_msgs::builtin_interfaces::Time;
    let time = writer.add_topic(&TopicInfo::new("/t", Stamp::ROS_TYPE, Stamp::definition()))?;
    for i in 0..8u32 {
        let p = Point {
            x: f64::from(i),
            y: 1.0,
            z: -2.5,
        };
        writer.write(
            point,
            1_000 + u64::from(i) * 100,
            &ppt_msgs::cdr::to_bytes(&p)?,
        )?;
        let t = Stamp {
            sec: i as i32,
            nanosec: 7,
        };
        writer.write(
            time,
            1_050 + u64::from(i) * 100,
            &ppt_msgs::cdr::to_bytes(&t)?,
        )?;
    }
    writer.finish()?;
    Ok(bag)
}

/// The one `.mcap` file of a bag folder.
fn mcap_file(bag: &Path) -> anyhow::Result<PathBuf> {
    for entry in std::fs::read_dir(bag).with_context(|| format!("reading {}", bag.display()))? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "mcap") {
            return Ok(path);
        }
    }
    bail!("no .mcap file in {}", bag.display())
}

/// `mcap`: a mutated `.mcap` file opened and read whole with `BagReader`.
fn mcap_target(dir: &Path) -> anyhow::Result<Target> {
    use ppt_rosbag::ChunkCompression;
    let mut seeds = Vec::new();
    for (name, c) in [
        ("zstd", ChunkCompression::Zstd),
        ("plain", ChunkCompression::None),
    ] {
        let bag = write_seed_bag(dir, name, c)?;
        let file = mcap_file(&bag)?;
        seeds.push(std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?);
        let _ = std::fs::remove_dir_all(&bag);
    }
    let file = dir.join("input.mcap");
    Ok(Target {
        name: "mcap",
        variants: vec![Variant {
            name: "file".into(),
            seeds,
        }],
        decode: Box::new(move |_, bytes| {
            std::fs::write(&file, bytes).map_err(err)?;
            read_bag(&file)
        }),
    })
}

/// `metadata`: a bag folder whose `metadata.yaml` is mutated, opened and read with `BagReader`.
fn metadata_target(dir: &Path) -> anyhow::Result<Target> {
    let bag = write_seed_bag(dir, "bag", ppt_rosbag::ChunkCompression::Zstd)?;
    let written = std::fs::read(bag.join("metadata.yaml")).context("reading the seed metadata")?;
    // The shipped sample's metadata too (its storage file is a copy of the small one).
    let file = mcap_file(&bag)?;
    std::fs::copy(&file, bag.join("sample_urban_0.mcap")).context("copying the seed bag")?;
    let sample = include_bytes!("../../../bags/sample_urban/metadata.yaml").to_vec();
    let meta = bag.join("metadata.yaml");
    Ok(Target {
        name: "metadata",
        variants: vec![Variant {
            name: "yaml".into(),
            seeds: vec![written, sample],
        }],
        decode: Box::new(move |_, bytes| {
            std::fs::write(&meta, bytes).map_err(err)?;
            read_bag(&bag)
        }),
    })
}

/// `kitti`: detection, label, tracking-result, oxts and calib files through `ppt_kitti`.
fn kitti_target() -> Target {
    let seed = |s: &str| vec![s.as_bytes().to_vec()];
    let variants = vec![
        Variant {
            name: "detections".into(),
            seeds: seed(include_str!("../../fuzz/seeds/kitti_detections.txt")),
        },
        Variant {
            name: "tracking".into(),
            seeds: vec![
                include_bytes!("../../fuzz/seeds/kitti_labels.txt").to_vec(),
                include_bytes!("../../fuzz/seeds/kitti_results.txt").to_vec(),
            ],
        },
        Variant {
            name: "oxts".into(),
            seeds: seed(include_str!("../../fuzz/seeds/kitti_oxts.txt")),
        },
        Variant {
            name: "calib".into(),
            seeds: seed(include_str!("../../fuzz/seeds/kitti_calib.txt")),
        },
    ];
    // The parsers' text entry points: the file versions only add `read_to_string`, which
    // refuses what is not UTF-8 as `from_utf8` does here.
    let file = Path::new("0000.txt");
    Target {
        name: "kitti",
        variants,
        decode: Box::new(move |v, bytes| {
            let text = std::str::from_utf8(bytes).map_err(err)?;
            match v {
                0 => drop(ppt_kitti::parse_detections_text(text, file)),
                1 => drop(ppt_kitti::parse_tracking_text(text, file)),
                2 => {
                    let parsed = ppt_kitti::parse_oxts_text(text, file);
                    let _ = ppt_kitti::poses_from_oxts(&parsed.items);
                }
                _ => return ppt_kitti::Calib::parse(text, file).map(drop).map_err(err),
            }
            Ok(())
        }),
    }
}

/// `table`: CSV/TSV tables through `ppt_dataset::parse_table` and the cleaning of
/// `ppt dataset from-table`.
fn table_target() -> Target {
    let file = Path::new("table.csv");
    let specs = [
        "frame,id,x,y,class",
        "frame,id,x,y",
        "frame,id,x,y,z,yaw,class",
    ];
    let seeds: [&[u8]; 3] = [
        include_bytes!("../../fuzz/seeds/table.csv"),
        include_bytes!("../../fuzz/seeds/table.tsv"),
        include_bytes!("../../fuzz/seeds/table_full.txt"),
    ];
    let variants = specs
        .iter()
        .zip(seeds)
        .map(|(s, seed)| Variant {
            name: s.replace(',', "-"),
            seeds: vec![seed.to_vec()],
        })
        .collect();
    Target {
        name: "table",
        variants,
        decode: Box::new(move |v, bytes| {
            let text = std::str::from_utf8(bytes).map_err(err)?;
            let columns: ppt_dataset::ColumnSpec = specs
                .get(v)
                .copied()
                .unwrap_or(specs[0])
                .parse()
                .map_err(err)?;
            let opts = ppt_dataset::TableImportOptions {
                columns,
                hz: 2.5,
                source: "fuzz".into(),
                log: "table".into(),
                default_class: ppt_geometry::ObjectClass::Car,
            };
            let table = ppt_dataset::parse_table_text(text, file, &opts).map_err(err)?;
            let _ = ppt_dataset::clean_table(&table, &ppt_dataset::CleanBounds::default());
            Ok(())
        }),
    }
}

/// `toml`: tracker configurations (`TrackerConfig::from_toml_str`, then a `Tracker` built from
/// what is accepted) and detector profiles (`DetectorCalibration::from_profile_str`).
fn toml_target() -> Target {
    let text = |s: &str| s.as_bytes().to_vec();
    let variants = vec![
        Variant {
            name: "tracker".into(),
            seeds: vec![
                text(include_str!("../../../configs/tracker/ab3dmot.toml")),
                text(include_str!(
                    "../../../configs/tracker/ab3dmot_original.toml"
                )),
                text(include_str!("../../../configs/tracker/centerpoint.toml")),
            ],
        },
        Variant {
            name: "detector".into(),
            seeds: vec![
                text(include_str!("../../../profiles/detectors/camera_poor.toml")),
                text(include_str!("../../../profiles/detectors/lidar_good.toml")),
                text(include_str!(
                    "../../../profiles/detectors/lidar_medium.toml"
                )),
                text(include_str!(
                    "../../../profiles/detectors/pointrcnn_kitti.toml"
                )),
                text(include_str!("../../../profiles/detectors/radar_noisy.toml")),
            ],
        },
    ];
    Target {
        name: "toml",
        variants,
        decode: Box::new(|v, bytes| {
            // The files are read with `read_to_string`, which refuses what is not UTF-8.
            let text = std::str::from_utf8(bytes).map_err(err)?;
            if v == 0 {
                let cfg = ppt_tracking::TrackerConfig::from_toml_str(text, "fuzz").map_err(err)?;
                ppt_tracking::Tracker::new(
                    cfg,
                    ppt_tracking::DetectorCalibration::assume_probabilities(),
                )
                .map(drop)
                .map_err(err)
            } else {
                ppt_tracking::DetectorCalibration::from_profile_str(text, "fuzz", "fuzz")
                    .map(drop)
                    .map_err(err)
            }
        }),
    }
}

/// `model`: the forecaster checkpoint through `ppt_forecast::load_model`, with a mutated
/// `config.json` (weights intact) or a mutated safetensors header (length prefix and JSON; the
/// tensor bytes after it are the shipped ones).
fn model_target() -> anyhow::Result<Target> {
    let config = include_bytes!("../../../models/forecaster_small/config.json").to_vec();
    let weights: &'static [u8] =
        include_bytes!("../../../models/forecaster_small/model.safetensors");
    let header_len = weights
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .context("the shipped weights have no header")?;
    let split = usize::try_from(header_len)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&n| n <= weights.len())
        .context("the shipped weights' header is longer than the file")?;
    let (header, body) = weights.split_at(split);
    let config_path = Path::new(ppt_forecast::CONFIG_FILE);
    let weights_path = Path::new(ppt_forecast::WEIGHTS_FILE);
    let shipped_config = String::from_utf8(config.clone()).context("the shipped config")?;
    let mut file = Vec::with_capacity(weights.len() + 1024);
    Ok(Target {
        name: "model",
        variants: vec![
            Variant {
                name: "config".into(),
                seeds: vec![config],
            },
            Variant {
                name: "header".into(),
                seeds: vec![header.to_vec()],
            },
        ],
        // `load_model` of the two files' contents (it only adds the reads; the config is read
        // with `read_to_string`, which refuses what is not UTF-8 as `from_utf8` does here).
        decode: Box::new(move |v, bytes| {
            let (text, weights) = if v == 0 {
                (std::str::from_utf8(bytes).map_err(err)?, weights)
            } else {
                file.clear();
                file.extend_from_slice(bytes);
                file.extend_from_slice(body);
                (shipped_config.as_str(), file.as_slice())
            };
            ppt_forecast::load_model_from(text, weights, config_path, weights_path)
                .map(drop)
                .map_err(err)
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panicking_target() -> Target {
        Target {
            name: "test",
            variants: vec![Variant {
                name: "bytes".into(),
                seeds: vec![b"hello world".to_vec()],
            }],
            decode: Box::new(|_, bytes| {
                if bytes.first() == Some(&0xff) {
                    panic!("first byte 0xff");
                }
                if bytes.len() > 11 {
                    return Err("too long".into());
                }
                Ok(())
            }),
        }
    }

    #[test]
    fn bench_fuzz_counts_a_panicking_input_and_saves_it() {
        let crashes = std::env::temp_dir().join(format!("ppt-fuzz-test-{}", std::process::id()));
        let mut target = panicking_target();
        let stats = fuzz(
            &mut target,
            Budget::Time(Duration::from_millis(300)),
            1,
            &crashes,
            Duration::from_secs(1),
            None,
        )
        .unwrap();
        assert!(stats.inputs > 10, "{stats:?}");
        assert!(stats.accepted > 0 && stats.rejected > 0, "{stats:?}");
        assert!(stats.failures > 0, "{stats:?}");
        assert_eq!(
            stats.inputs,
            stats.accepted + stats.rejected + stats.failures
        );
        let first = &stats.saved[0];
        let saved = std::fs::read(first).unwrap();
        assert_eq!(saved.first(), Some(&0xff));
        let note = std::fs::read_to_string(first.with_extension("txt")).unwrap();
        assert!(note.contains("first byte 0xff"), "{note}");
        assert!(first
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .starts_with("test.bytes."));
        // A budget of inputs tries exactly that many.
        let stats = fuzz(
            &mut target,
            Budget::Inputs(500),
            3,
            &crashes,
            Duration::from_secs(1),
            None,
        )
        .unwrap();
        assert_eq!(stats.inputs, 500, "{stats:?}");
        std::fs::remove_dir_all(&crashes).unwrap();
    }

    #[test]
    fn bench_fuzz_counts_a_slow_call_as_a_hang() {
        let crashes = std::env::temp_dir().join(format!("ppt-fuzz-slow-{}", std::process::id()));
        let mut target = Target {
            name: "slow",
            variants: vec![Variant {
                name: "bytes".into(),
                seeds: vec![b"ab".to_vec()],
            }],
            decode: Box::new(|_, bytes| {
                if bytes.is_empty() {
                    std::thread::sleep(Duration::from_millis(30));
                }
                Ok(())
            }),
        };
        let stats = fuzz(
            &mut target,
            Budget::Time(Duration::from_millis(300)),
            2,
            &crashes,
            Duration::from_millis(20),
            None,
        )
        .unwrap();
        assert!(stats.failures > 0, "{stats:?}");
        let note = std::fs::read_to_string(stats.saved[0].with_extension("txt")).unwrap();
        assert!(note.starts_with("hang"), "{note}");
        assert!(std::fs::read(&stats.saved[0]).unwrap().is_empty());
        std::fs::remove_dir_all(&crashes).unwrap();
    }

    #[test]
    fn bench_fuzz_seeds_of_every_target_are_accepted() {
        let dir = std::env::temp_dir().join(format!("ppt-fuzz-seeds-{}", std::process::id()));
        for name in TARGETS {
            let work = dir.join(name);
            std::fs::create_dir_all(&work).unwrap();
            let mut target = build_target(name, &work).unwrap();
            for v in 0..target.variants.len() {
                for seed in target.variants[v].seeds.clone() {
                    let vname = target.variants[v].name.clone();
                    (target.decode)(v, &seed)
                        .unwrap_or_else(|e| panic!("{name} {vname}: seed rejected: {e}"));
                }
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
