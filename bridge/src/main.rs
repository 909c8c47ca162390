//! bridge: carries a run's channels between hosts over zenoh, so that actors on other hosts
//! can join a cluster. Run one beside the replay server and learner (`--listen`), and one
//! on each actor host (`--connect`): the actors there use iceoryx2 as on one machine.
//!
//! iceoryx2 0.10 has no zenoh gateway of its own (its tunnel crates stopped at 0.8), hence
//! this small bridge; zenoh does all the networking (sessions, reconnection, flow control).
//! See `routes` for what crosses the link and how, `link` for endpoints and security.

mod flow;
mod link;
mod routes;
mod stats;

use anyhow::{anyhow, Context as _, Result};
use clap::Parser;
use routes::{inbound, outbound, Context, Delivery};
use std::path::PathBuf;
use std::time::Duration;
use tracing::info;
use transport::role::{shutdown_flag, stopping, CsvWriter, RoleArgs};
use transport::{Channel, Transport};
use zenoh::Wait;

#[derive(Parser)]
#[command(about = "Carries a run's channels over zenoh to and from actors on other hosts")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Hub side (beside replay server and learner): listen on this endpoint, e.g.
    /// tcp/10.0.0.1:7447 (repeatable). Plain tcp must name an address, not 0.0.0.0.
    #[arg(long)]
    listen: Vec<String>,
    /// Remote side (beside actors): connect to the hub's endpoint (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// A zenoh config file (JSON5) to start from: TLS certificates, user/password
    /// authentication, lease. Mode, endpoints and scouting are set by the bridge.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Name of this bridge in its node names and `bridge-<name>.csv` (default: `hub`, or
    /// `remote-<pid>`).
    #[arg(long)]
    name: Option<String>,
}

fn main() {
    transport::role::init_logging();
    if let Err(e) = run(Args::parse()) {
        transport::role::exit_failed("bridge", &format!("{e:#}"));
    }
}

type Job<'a> = Box<dyn FnOnce() -> Result<()> + Send + 'a>;

/// The forwarding threads of each side (see `routes` for the semantics of each).
fn jobs<'a>(ctx: &'a Context, side: &link::Side) -> Vec<(&'static str, Job<'a>)> {
    use Delivery::{Latest, Lossless};
    match side {
        link::Side::Hub { .. } => vec![
            (
                "episodes in",
                Box::new(move || inbound::<f32>(ctx, Channel::Episodes, Lossless)),
            ),
            (
                "eval in",
                Box::new(move || inbound::<u8>(ctx, Channel::Eval, Lossless)),
            ),
            (
                "weights out",
                Box::new(move || outbound::<f32>(ctx, Channel::Weights, Latest, true, false)),
            ),
            (
                "goals out",
                Box::new(move || outbound::<f32>(ctx, Channel::Goals, Latest, true, false)),
            ),
            // The replay server's durable acknowledgements, for the remote actors' windows.
            (
                "episode acks out",
                Box::new(move || outbound::<u8>(ctx, Channel::EpisodeAcks, Latest, true, false)),
            ),
            (
                "replay status out",
                Box::new(move || outbound::<u8>(ctx, Channel::ReplayStatus, Latest, true, true)),
            ),
            (
                "learner status out",
                Box::new(move || outbound::<u8>(ctx, Channel::LearnerStatus, Latest, true, true)),
            ),
            // Local and remote evaluations alike, as JSON metrics only.
            (
                "eval metrics",
                Box::new(move || outbound::<u8>(ctx, Channel::Eval, Latest, false, true)),
            ),
        ],
        link::Side::Remote { .. } => vec![
            (
                "episodes out",
                Box::new(move || routes::outbound_episodes(ctx)),
            ),
            (
                "eval out",
                Box::new(move || outbound::<u8>(ctx, Channel::Eval, Lossless, true, false)),
            ),
            (
                "weights in",
                Box::new(move || inbound::<f32>(ctx, Channel::Weights, Latest)),
            ),
            (
                "goals in",
                Box::new(move || inbound::<f32>(ctx, Channel::Goals, Latest)),
            ),
            (
                "episode acks in",
                Box::new(move || inbound::<u8>(ctx, Channel::EpisodeAcks, Latest)),
            ),
            (
                "replay status in",
                Box::new(move || inbound::<u8>(ctx, Channel::ReplayStatus, Latest)),
            ),
            (
                "learner status in",
                Box::new(move || inbound::<u8>(ctx, Channel::LearnerStatus, Latest)),
            ),
        ],
    }
}

fn run(args: Args) -> Result<()> {
    let side = link::Side::from_args(&args.listen, &args.connect)?;
    let role = args.role.resolve()?;
    let name = args.name.clone().unwrap_or_else(|| match side {
        link::Side::Hub { .. } => "hub".into(),
        link::Side::Remote { .. } => format!("remote-{}", std::process::id()),
    });
    config::RunName::new(&name).map_err(|e| anyhow!("--name: {e}"))?;
    let zenoh_config = link::zenoh_config(&side, args.zenoh_config.as_deref())?;
    let spec = envs::spec(&role.config.env).context("the environment's dimensions")?;
    let stop = shutdown_flag()?;
    let session = zenoh::open(zenoh_config)
        .wait()
        .map_err(|e| anyhow!("opening the zenoh session: {e}"))?;
    let ctx = Context {
        run: role.run.clone(),
        session,
        stop,
        stats: stats::Stats::default(),
        bridge: role.config.bridge.clone(),
        expected: routes::Expected {
            run_id: role.run.id(),
            episode: spec.episode_layout(0),
            max_episode_len: spec.max_episode_steps as u32,
        },
        name: format!("bridge-{name}"),
    };
    let mut csv = CsvWriter::create(
        &role.run_path.join(format!("bridge-{name}.csv")),
        &stats::Stats::csv_header(),
    )?;
    let transport = Transport::open(&role.run, &format!("bridge-{name}"))?;
    if let link::Side::Remote { .. } = side {
        // On a host (or mount namespace) that has the run's replay server, a remote bridge
        // would send the run's own episodes back to it: refuse.
        transport.cleanup_dead_nodes();
        if transport.subscriber_count(Channel::Episodes)? > 0 {
            anyhow::bail!(
                "something on this host already takes run `{}`'s episodes (its replay server, \
                 or another remote bridge): a remote bridge belongs on an actor host without one",
                role.run
            );
        }
    }
    info!(
        run = %role.run,
        side = side.name(),
        endpoints = ?side.endpoints(),
        zid = %ctx.session.zid(),
        "bridge ready"
    );

    let jobs = jobs(&ctx, &side);
    let result = std::thread::scope(|s| -> Result<()> {
        let ctx = &ctx;
        let mut threads: Vec<_> = jobs
            .into_iter()
            .map(|(what, job)| (what, s.spawn(job)))
            .collect();
        // Once a second: stats, dead-node cleanup (on an actor host nobody else does it),
        // and a thread that failed stops the bridge with its error.
        let mut failure = None;
        while !stopping(&ctx.stop) {
            std::thread::sleep(Duration::from_secs(1));
            ctx.stats.write_row(&mut csv)?;
            transport.cleanup_dead_nodes();
            let finished = threads.iter().position(|(_, t)| t.is_finished());
            if let (Some(i), false) = (finished, stopping(&ctx.stop)) {
                let (what, thread) = threads.swap_remove(i);
                ctx.stop.store(true, std::sync::atomic::Ordering::Relaxed);
                failure = Some(match thread.join() {
                    Ok(Ok(())) => anyhow!("the {what} thread stopped early"),
                    Ok(Err(e)) => e.context(format!("{what} failed")),
                    Err(_) => anyhow!("the {what} thread panicked"),
                });
            }
        }
        for (what, thread) in threads {
            match thread.join() {
                Ok(r) => r.with_context(|| format!("{what} failed"))?,
                Err(_) => return Err(anyhow!("the {what} thread panicked")),
            }
        }
        failure.map_or(Ok(()), Err)
    });
    ctx.stats.write_row(&mut csv)?;
    info!(summary = %ctx.stats.summary(), "bridge stopping");
    // Give zenoh a moment to flush what is queued before the session closes.
    std::thread::sleep(Duration::from_millis(300));
    ctx.session
        .close()
        .wait()
        .map_err(|e| anyhow!("closing the zenoh session: {e}"))?;
    result
}
