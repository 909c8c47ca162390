//! replay-server: receives whole episodes from actors, stores them, and serves HER-relabelled,
//! rate-limited batches to the learner from a prefetch queue of loaned shared-memory samples.
//! The loop's state and steps are in `server/`.

mod server;

use anyhow::Result;
use clap::Parser;
use std::time::Duration;
use tracing::info;
use transport::claim::RunClaim;
use transport::role::{init_logging, shutdown_flag, stopping, RoleArgs};

#[derive(Parser)]
#[command(about = "Replay server of a goal-conditioned RL run")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Start from the run's newest complete and intact replay checkpoint (a corrupt one is
    /// reported and the previous one tried; with none, start empty).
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
    while !stopping(&stop) {
        if !server.round()? {
            std::thread::sleep(Duration::from_micros(100));
        }
    }
    server.finish()
}
