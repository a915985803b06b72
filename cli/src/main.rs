//! `ppt`: the command-line front of ppt-ros. Each subcommand lives in its own module under `cmd/`;
//! this file only parses arguments and dispatches.

#[macro_use]
mod out;
mod cmd;

use clap::{Parser, Subcommand};

/// mimalloc instead of the system allocator: the forecaster allocates megabyte-sized tensors on
/// every frame, and glibc serves those with fresh `mmap`s whose page faults doubled inference
/// latency at 64 agents (18 ms vs 9.7 ms single-threaded in `ppt bench forecaster`). Version 2
/// (the `v2` feature), not the crate's default 3: under 3.3 the tracker node's memory grew
/// 5.5 % in 25 minutes of `ppt bench soak` at 300 agents (mean anonymous memory 75.5 to
/// 80.4 MB), under 2.3 it stayed flat and 17 MB lower (docs/reliability.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The default log filter: our own lines at `info`, the middleware's errors only.
const DEFAULT_LOG: &str = "info,rustdds=error,ros2_client=error";

/// Pseudo-labeled trajectories for motion forecasting: import, simulate, track, forecast, record.
#[derive(Parser)]
#[command(name = "ppt", version, about)]
struct Cli {
    /// Log filter (tracing's env-filter syntax), e.g. `debug` or `ppt_tracking=debug`. The
    /// default keeps the DDS libraries (RustDDS, ros2-client) to errors: at `info` they print
    /// thousands of discovery lines a minute; `--log info` or `--log rustdds=info` shows them.
    #[arg(long, global = true, default_value = DEFAULT_LOG, env = "PPT_LOG")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect rosbag2 bags.
    #[command(subcommand)]
    Bag(cmd::bag::BagCommand),
    /// Import datasets into rosbag2 bags.
    #[command(subcommand)]
    Import(cmd::import::ImportCommand),
    /// Evaluate detections, tracks or forecasts against ground truth.
    #[command(subcommand)]
    Eval(cmd::eval::EvalCommand),
    /// Benchmarks that print a table.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
    /// Simulate a drive with a suite of detectors and write it as a bag.
    Sim(cmd::sim::SimArgs),
    /// Run detections -> tracker -> forecaster -> recorder in one process over a bag.
    Run(cmd::run::RunArgs),
    /// Track detections (KITTI mode: --kitti DATA --kitti-out DIR).
    Track(cmd::kitti_tracking::TrackArgs),
    /// Fit a detector's score calibration from labelled data into its profile.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Run one pipeline stage as a ROS 2 node (detections, tracker, forecaster, recorder; echo and
    /// probe for recording and timing) with --ros-args.
    Node(cmd::node::NodeArgs),
    /// Start the four pipeline nodes as processes (optionally fed by a bag, recorded to a
    /// bag) and stop them cleanly on SIGINT/SIGTERM.
    Launch(cmd::launch::LaunchArgs),
    /// Publish a bag's topics on DDS with their original timing.
    Play(cmd::play::PlayArgs),
    /// Draw bags as bird's-eye frames (ego, detections, tracks, forecasts, ground truth) into
    /// PNGs, an animated GIF or an MP4.
    Render(cmd::render::RenderArgs),
    /// Train (pretrain or finetune) the motion forecaster on trajectory datasets.
    Train(cmd::train::TrainArgs),
    /// Build trajectory datasets (Parquet + manifest) from KITTI or CSV/TSV tables.
    #[command(subcommand)]
    Dataset(cmd::dataset::DatasetCommand),
    /// Run a PPT study (experiments/*.toml) and write its report.
    Experiment(cmd::experiment::ExperimentArgs),
    /// Export a trajectory dataset for other forecasting frameworks (Argoverse 2 scenarios).
    #[command(subcommand)]
    Export(cmd::export::ExportCommand),
    /// Model registries of the online trainer: versions, the live one, rollback, rounds.
    #[command(subcommand)]
    Models(cmd::models::ModelsCommand),
}

/// Candle runs single-threaded unless `CANDLE_NUM_THREADS` (its element-wise ops) and
/// `RAYON_NUM_THREADS` (its matrix products, which candle 0.11 sizes from that variable only)
/// say otherwise. Its worker pool spin-waits at every op, so when another process takes a core
/// the descheduled worker stalls the whole computation (64-agent inference: 61 ms median with 2
/// threads on a busy 2-core machine, 7 ms with one). Without `RAYON_NUM_THREADS` candle also
/// counts the physical cores by reading `/proc/cpuinfo` on every matrix product, which was 80% of
/// a one-agent forecast. Work that can use several cores splits at a coarser grain instead
/// (`ppt experiment` runs its seeds in parallel, the forecaster its batches), on rayon's global
/// pool, which is therefore given every core explicitly. Must run before the first tensor op and
/// the first parallel iterator.
fn default_single_threaded_candle() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
        let cores = std::thread::available_parallelism().map_or(1, usize::from);
        // Only fails when the global pool already exists, which is then kept.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(cores)
            .build_global();
    }
}

/// Turns transparent huge pages off for this process. mimalloc asks for them on its arenas, and
/// with the kernel's usual `madvise` setting every first touch of a 2 MiB region then zeroes the
/// whole huge page inside the page fault: with the nodes idle between 10 Hz frames, that was
/// most of the tracker's and the forecaster's tail latency (`ppt bench pipeline`, 100 agents,
/// learned model: tracker step p99 6.1 ms -> 1.0 ms, end-to-end p99 57 ms -> 28 ms, same
/// machine, back to back). The setting covers memory mapped before it too, as the kernel checks
/// it at fault time; it fails only on kernels without it, where nothing changes.
fn no_transparent_huge_pages() {
    // SAFETY: PR_SET_THP_DISABLE takes integer arguments only and touches no memory of ours.
    let rc = unsafe { libc::prctl(libc::PR_SET_THP_DISABLE, 1, 0, 0, 0) };
    if rc != 0 {
        tracing::debug!(
            "transparent huge pages stay as they are: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// How long mimalloc keeps freed memory before returning it to the system, ms, unless
/// `MIMALLOC_PURGE_DELAY` says otherwise. Its default, 10 ms, returns a training step's
/// megabyte-sized tensors between the steps that reuse them: `ppt bench train --size base` was
/// 669-787 samples/s at 10 ms, 817-831 at 1,000 ms (torch 825-895, same minutes). The memory
/// kept is what was in use a second before, so it does not grow.
const PURGE_DELAY_MS: std::ffi::c_long = 1000;

/// `mi_option_purge_delay` in mimalloc 2's `mi_option_t` (its `include/mimalloc.h`; the sys
/// crate names the options around it but not this one).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Sets mimalloc's options (before anything large is allocated); nothing when the linked
/// mimalloc is not version 2, whose option numbers these are.
fn allocator_options() {
    // SAFETY: `mi_version` reads a constant; `mi_option_set` sets an integer option (mimalloc's
    // options are atomics, safe to set at any time from any thread).
    // (mimalloc reads its environment at start-up, before main, so `mi_option_set_default`
    // would find the option set already: the variable is looked at here.)
    unsafe {
        if libmimalloc_sys::mi_version() / 10_000 == 2
            && std::env::var_os("MIMALLOC_PURGE_DELAY").is_none()
        {
            libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY_MS);
        }
    }
}

/// Returns what the calling thread freed, and mimalloc's arenas what any thread freed, to the
/// system now rather than on mimalloc's later activity ([`ppt_nodes::set_memory_release`]).
fn release_freed_memory() {
    // SAFETY: `mi_collect` only walks mimalloc's own structures; it takes no pointer of ours.
    unsafe { libmimalloc_sys::mi_collect(true) }
}

fn main() -> std::process::ExitCode {
    allocator_options();
    ppt_nodes::set_memory_release(release_freed_memory);
    let cli = Cli::parse();
    default_single_threaded_candle();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(&cli.log))
        .with_writer(std::io::stderr)
        .init();
    no_transparent_huge_pages();
    let result = match cli.command {
        Command::Bag(c) => c.run(),
        Command::Import(c) => c.run(),
        Command::Eval(c) => c.run(),
        Command::Bench(c) => c.run(),
        Command::Sim(c) => c.run(),
        Command::Run(c) => c.run(),
        Command::Track(c) => c.run(),
        Command::Calibrate(c) => c.run(),
        Command::Node(c) => c.run(),
        Command::Launch(c) => c.run(),
        Command::Play(c) => c.run(),
        Command::Render(c) => c.run(),
        Command::Train(c) => cmd::train::run(c),
        Command::Dataset(c) => c.run(),
        Command::Experiment(c) => c.run(),
        Command::Export(c) => c.run(),
        Command::Models(c) => c.run(),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<cmd::interrupt::Interrupted>() {
            Some(stop) => {
                eprintln!("ppt: {stop}");
                std::process::ExitCode::from(stop.exit_code())
            }
            None => {
                eprintln!("error: {}", out::error_line(&e));
                std::process::ExitCode::FAILURE
            }
        },
    }
}

#[cfg(test)]
mod tests {
    /// Resident memory of this process, bytes (`bench_pipeline`'s reading of `VmRSS`).
    fn rss_bytes() -> u64 {
        crate::cmd::bench_pipeline::rss_kb(std::process::id()).expect("VmRSS of this process")
            * 1024
    }

    #[test]
    fn release_freed_memory_returns_what_mimalloc_kept() {
        // The node processes' purge delay, under which mimalloc keeps freed memory resident.
        super::allocator_options();
        const MB: u64 = 1 << 20;
        // 256 MB in 64 KB blocks (the size of a recorder track's states), every page touched;
        // large beside what the tests running alongside allocate meanwhile.
        let blocks: Vec<Vec<u8>> = (0..4096).map(|_| vec![1u8; 64 << 10]).collect();
        let held = rss_bytes();
        drop(blocks);
        let freed = rss_bytes();
        super::release_freed_memory();
        let released = rss_bytes();
        let (on_its_own, returned) = (
            held.saturating_sub(freed) / MB,
            held.saturating_sub(released) / MB,
        );
        assert!(
            on_its_own < 128,
            "mimalloc returned {on_its_own} of 256 MB freed on its own: nothing for the release to do"
        );
        assert!(
            returned >= 192,
            "only {returned} of 256 MB freed went back to the system (held {} MB)",
            held / MB
        );
    }
}
