//! replay-server: receives whole episodes from actors, stores them, and serves HER-relabelled,
//! rate-limited batches to the learner from a prefetch queue of loaned shared-memory samples.
//! The loop's state and steps are in `server/`.

mod server;

use anyhow::Result;
use clap::Parser;
use std::time::Duration;
use tracing::info;
use transport::claim::RunClaim;
use transport::role::{init_logging, shutdown_flag, stopping, IdleBackoff, RoleArgs};

/// The loop's sleep after an idle round, shortest and longest ([`IdleBackoff`]). The longest
/// stays well below what the learner's queue of sent batches covers (two updates, 4 ms or
/// more) and below `replay.wal_commit_ms`'s default (10 ms). Against a fixed 100 us poll, on
/// the 2-core Zen 5 EPYC with the default cluster (SAC + HER): the server's wake-ups fell
/// from about 5,300 to 1,650 a second and its CPU from 0.12 to 0.05 of a core, the learner's
/// preemptions from 6,300-7,600 to 2,500 a second, and its updates per second rose 1.16x
/// (median of 5 alternated rounds on the AVX2 paths) and 1.08x (3 rounds, AVX-512).
const IDLE_SLEEP: (Duration, Duration) = (Duration::from_micros(50), Duration::from_millis(1));

#[derive(Parser)]
#[command(about = "Replay server of a goal-conditioned RL run")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Start from the run's newest complete and intact replay checkpoint (a corrupt one is
    /// reported and the previous one tried; with none yet, start empty; with every one
    /// present unusable, stop with the reasons).
    #[arg(long)]
    resume: bool,
}

fn main() {
    init_logging();
    if let Err(e) = run(Args::parse()) {
        transport::role::exit_failed("replay-server", &format!("{e:#}"));
    }
}

fn run(args: Args) -> Result<()> {
    let ctx = args.role.resolve()?;
    // Started alone, the replay server claims the run's name (under a launcher, the
    // launcher holds the claim).
    let _claim = RunClaim::acquire_unless_owned(&ctx.run, "replay-server")?;
    let stop = shutdown_flag()?;
    let mut server = server::ReplayServer::new(&ctx, args.resume)?;
    let (rc, lc) = (&ctx.config.replay, &ctx.config.learner);
    info!(run = %ctx.run, capacity = rc.capacity, batch = lc.batch_size, "replay server ready");
    let mut idle = IdleBackoff::new(IDLE_SLEEP.0, IDLE_SLEEP.1);
    while !stopping(&stop) {
        idle.after_round(server.round()?);
    }
    server.finish()
}
