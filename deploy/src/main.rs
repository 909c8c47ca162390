//! cluster: the launcher of a run. Starts the replay server, the learner, N training actors
//! and one eval actor as separate processes from one experiment config, shows progress
//! (environment steps, updates, success), writes every role's log and a progress CSV under
//! `<run_dir>/<run>/`, and stops every process (and removes the run's shared-memory files)
//! on Ctrl-C, SIGTERM, at the step budget, or when a core role dies.

use anyhow::{bail, Context, Result};
use clap::Parser;
use protocol::message::ControlMessage;
use protocol::role::{init_logging, CsvWriter, RoleArgs};
use protocol::transport::{Channel, Transport};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::process::{Child, Command};
use tracing::{error, info, warn};

#[derive(Parser)]
#[command(about = "Start and supervise a local training cluster")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Training actors (overrides `run.actors`).
    #[arg(long)]
    actors: Option<u32>,
    /// Environment-step budget (overrides `run.env_steps`).
    #[arg(long)]
    env_steps: Option<u64>,
    /// Directory holding the role binaries (default: next to this executable).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Master seed (overrides `run.seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Start no eval actor.
    #[arg(long)]
    no_eval: bool,
    /// Start the learner with `--no-train` (it only consumes batches: measures the hand-off).
    #[arg(long)]
    no_train: bool,
}

struct Role {
    name: String,
    child: Child,
    core: bool,
}

fn main() {
    init_logging();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    if let Err(e) = runtime.block_on(run(Args::parse())) {
        error!("cluster failed: {e:#}");
        std::process::exit(1);
    }
}

fn spawn(
    bin_dir: &Path,
    bin: &str,
    name: &str,
    args: &[String],
    log_dir: &Path,
    core: bool,
) -> Result<Role> {
    let exe = bin_dir.join(bin);
    if !exe.exists() {
        bail!(
            "role binary {} not found (build with `cargo build --release`, or pass --bin-dir)",
            exe.display()
        );
    }
    let log = std::fs::File::create(log_dir.join(format!("{name}.log")))
        .with_context(|| format!("creating the log of {name}"))?;
    let child = Command::new(&exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))?;
    info!(role = name, pid = child.id(), "started");
    Ok(Role {
        name: name.to_string(),
        child,
        core,
    })
}

async fn run(args: Args) -> Result<()> {
    let ctx = args.role.resolve()?;
    let mut config = ctx.config.clone();
    if let Some(a) = args.actors {
        config.run.actors = a;
    }
    if let Some(s) = args.env_steps {
        config.run.env_steps = s;
    }
    if let Some(s) = args.seed {
        config.run.seed = s;
    }
    config.validate()?;
    // Fail before starting anything if the environment cannot be built (e.g. a bad maze).
    envs::make(&config.env).with_context(|| format!("env (maze `{}`)", config.env.maze))?;
    // The effective config lives in the run directory: attached actors read the same one.
    let config_path = ctx.run_path.join("config.toml");
    std::fs::write(&config_path, config.to_toml()).context("writing the run's config")?;
    let log_dir = ctx.run_path.join("logs");
    std::fs::create_dir_all(&log_dir)?;
    let bin_dir = match args.bin_dir {
        Some(d) => d,
        None => std::env::current_exe()?
            .parent()
            .context("executable has no directory")?
            .to_path_buf(),
    };
    let common = vec![
        "--config".to_string(),
        config_path.display().to_string(),
        "--run".to_string(),
        ctx.run.to_string(),
        "--run-dir".to_string(),
        config.run.run_dir.display().to_string(),
    ];

    let transport = Transport::open(&ctx.run, "cluster")?;
    let replay_status = transport.control_subscriber(Channel::ReplayStatus)?;
    let learner_status = transport.control_subscriber(Channel::LearnerStatus)?;
    let evals = transport.control_subscriber(Channel::Eval)?;

    let mut roles = vec![
        spawn(
            &bin_dir,
            "replay-server",
            "replay-server",
            &common,
            &log_dir,
            true,
        )?,
        spawn(
            &bin_dir,
            "learner",
            "learner",
            &[
                common.clone(),
                if args.no_train {
                    vec!["--no-train".into()]
                } else {
                    vec![]
                },
            ]
            .concat(),
            &log_dir,
            true,
        )?,
    ];
    for i in 0..config.run.actors {
        let mut a = common.clone();
        a.extend(["--id".to_string(), (i + 1).to_string()]);
        roles.push(spawn(
            &bin_dir,
            "actor",
            &format!("actor-{}", i + 1),
            &a,
            &log_dir,
            false,
        )?);
    }
    if !args.no_eval {
        let mut a = common.clone();
        a.extend(["--id".to_string(), "0".to_string(), "--eval".to_string()]);
        roles.push(spawn(&bin_dir, "actor", "eval", &a, &log_dir, false)?);
    }
    info!(run = %ctx.run, dir = %ctx.run_path.display(), actors = config.run.actors, budget = config.run.env_steps, "cluster running; Ctrl-C stops it");

    let mut progress = CsvWriter::create(&ctx.run_path.join("progress.csv"), "elapsed_s,env_steps,episodes,updates,weight_version,recent_train_success,hard_success,rejected")?;
    let started = Instant::now();
    let mut ticker = tokio::time::interval(Duration::from_secs(2));
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let (mut replay, mut learner, mut hard_success) =
        (Default::default(), Default::default(), f32::NAN);
    let outcome: Result<()> = loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => { info!("Ctrl-C: stopping the run"); break Ok(()); }
            _ = sigterm.recv() => { info!("SIGTERM: stopping the run"); break Ok(()); }
            _ = ticker.tick() => {}
        }
        if let Some(ControlMessage::Replay(s)) = replay_status.latest()? {
            replay = s;
        }
        if let Some(ControlMessage::Learner(s)) = learner_status.latest()? {
            learner = s;
        }
        while let Some(m) = evals.receive()? {
            if let Ok(ControlMessage::Eval(r)) = m {
                hard_success = r.hard_success;
            }
        }
        let r: &protocol::ReplayStatus = &replay;
        let l: &protocol::LearnerStatus = &learner;
        info!(
            env_steps = r.inserted_transitions,
            episodes = r.inserted_episodes,
            updates = l.updates,
            weight_version = l.weight_version,
            updates_per_s = l.updates_per_s,
            train_success = r.recent_success,
            hard_success,
            rejected = r.rejected_messages,
            "progress"
        );
        progress.row(&[
            format!("{:.1}", started.elapsed().as_secs_f32()),
            r.inserted_transitions.to_string(),
            r.inserted_episodes.to_string(),
            l.updates.to_string(),
            l.weight_version.to_string(),
            format!("{:.4}", r.recent_success),
            format!("{hard_success:.4}"),
            r.rejected_messages.to_string(),
        ])?;
        if r.inserted_transitions >= config.run.env_steps {
            info!(env_steps = r.inserted_transitions, "step budget reached");
            break Ok(());
        }
        let mut failed = None;
        for role in roles.iter_mut() {
            if let Some(status) = role.child.try_wait()? {
                if role.core {
                    failed = Some(format!(
                        "{} exited ({status}); see {}/{}.log",
                        role.name,
                        log_dir.display(),
                        role.name
                    ));
                } else {
                    warn!(role = %role.name, %status, "actor exited; the run continues");
                }
            }
        }
        roles.retain_mut(|r| r.core || matches!(r.child.try_wait(), Ok(None)));
        if let Some(why) = failed {
            break Err(anyhow::anyhow!(why));
        }
    };
    stop_all(&mut roles).await;
    drop((replay_status, learner_status, evals));
    let cleaned = transport.cleanup_dead_nodes();
    drop(transport);
    let removed = protocol::transport::remove_run_files(&ctx.run);
    info!(cleaned, removed, dir = %ctx.run_path.display(), "run stopped");
    outcome
}

/// SIGTERM to every role (actors first, so no episode is cut by a missing replay server),
/// then SIGKILL whatever has not exited after 10 s.
async fn stop_all(roles: &mut [Role]) {
    roles.sort_by_key(|r| r.core);
    for role in roles.iter() {
        if let Some(pid) = role.child.id() {
            // SAFETY: plain syscall on a pid we spawned and have not reaped.
            unsafe { libc::kill(pid as i32, libc::SIGTERM) };
        }
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for role in roles.iter_mut() {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, role.child.wait()).await {
            Ok(Ok(status)) => info!(role = %role.name, %status, "stopped"),
            _ => {
                warn!(role = %role.name, "did not stop in time; killing it");
                let _ = role.child.kill().await;
            }
        }
    }
}
