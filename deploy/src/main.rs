//! cluster: the launcher of a run. Starts the replay server, the learner, N training actors
//! and one eval actor as separate processes from one experiment config, shows progress
//! (environment steps, updates, success), writes every role's log and a progress CSV under
//! `<run_dir>/<run>/`, and stops every process (and removes the run's shared-memory files)
//! on Ctrl-C, SIGTERM or at the step budget.
//!
//! Supervision: a role that dies is restarted after a backoff (`run.restart_backoff_s`,
//! doubled per restart) up to `run.restart_limit` times; the learner and the replay server
//! come back with `--resume` (from their checkpoints), actors with a new incarnation. Past the limit a core
//! role (replay server, learner) stops the run with an error, an actor is given up.

use anyhow::{bail, Context, Result};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::process::{Child, Command};
use tracing::{info, warn};
use transport::claim::RunClaim;
use transport::role::{CsvWriter, RoleArgs};
use transport::tensorboard::EventFile;
use transport::{Channel, Transport};
use wire::message::ControlMessage;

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
    /// Also start a zenoh bridge listening here (e.g. tcp/10.0.0.1:7447; repeatable), so
    /// that actor hosts can join (`cluster --connect` there). Needs `cargo build --release -p bridge`.
    #[arg(long, conflicts_with = "connect")]
    bridge_listen: Vec<String>,
    /// Actor-host mode: start only a bridge connected to the hub's endpoint and the actors
    /// (no replay server, learner or eval actor); progress comes from the hub.
    #[arg(long)]
    connect: Vec<String>,
    /// zenoh config file (JSON5: TLS, authentication) for the bridge.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
}

/// How to start a role again.
#[derive(Clone)]
struct Recipe {
    bin: &'static str,
    /// Runs `python -m gcrl.actor` with this interpreter instead of `bin` (the actors of a
    /// gymnasium environment).
    python: Option<String>,
    name: String,
    args: Vec<String>,
    /// Extra arguments for a restart (the learner resumes from its checkpoint).
    restart_args: Vec<String>,
    core: bool,
}

struct Role {
    recipe: Recipe,
    /// `None` while waiting to be restarted.
    child: Option<Child>,
    restarts: u32,
    restart_at: Option<Instant>,
}

mod progress;

fn main() {
    progress::init_logging();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    if let Err(e) = runtime.block_on(run(Args::parse())) {
        transport::role::exit_failed("cluster", &format!("{e:#}"));
    }
}

/// The program a role runs, which must exist.
fn executable(bin_dir: &Path, recipe: &Recipe) -> Result<PathBuf> {
    let bin = recipe.bin;
    let exe = match &recipe.python {
        Some(python) => PathBuf::from(python),
        None => bin_dir.join(bin),
    };
    if recipe.python.is_some() && !exe.exists() {
        bail!(
            "the Python interpreter {} of [env.gymnasium] python is missing (deploy/setup.sh \
             makes .venv)",
            exe.display()
        );
    }
    if !exe.exists() {
        let build = if bin == "bridge" {
            "cargo build --release -p bridge"
        } else {
            "cargo build --release"
        };
        bail!(
            "role binary {} not found (build with `{build}`, or pass --bin-dir)",
            exe.display()
        );
    }
    Ok(exe)
}

fn spawn(bin_dir: &Path, recipe: &Recipe, restart: bool, log_dir: &Path) -> Result<Child> {
    let name = recipe.name.as_str();
    let exe = executable(bin_dir, recipe)?;
    // Appended to: a restarted role's log follows its predecessor's, after a marker line.
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log_dir.join(format!("{name}.log")))
        .with_context(|| format!("opening the log of {name}"))?;
    std::io::Write::write_all(
        &mut log,
        format!("{START_MARKER} {name} (restart: {restart})\n").as_bytes(),
    )
    .with_context(|| format!("writing the log of {name}"))?;
    let extra = if restart {
        &recipe.restart_args[..]
    } else {
        &[]
    };
    let mut command = Command::new(&exe);
    if recipe.python.is_some() {
        command.args(["-m", "gcrl.actor"]);
    }
    command
        .args(&recipe.args)
        .args(extra)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .kill_on_drop(true)
        .env(transport::claim::OWNER_ENV, std::process::id().to_string());
    // A launcher that is killed (SIGKILL, OOM) cannot stop its roles; the kernel tells each
    // of them with a SIGTERM instead, and they stop as on Ctrl-C (the learner and the
    // replay server write their checkpoints). The runtime is single-threaded, so the thread
    // that spawns (whose exit the signal follows) is the launcher's main thread.
    let launcher = std::process::id() as libc::pid_t;
    // SAFETY: between fork and exec the closure calls only prctl and getppid, both
    // async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher may have died before the line above took effect.
            if libc::getppid() != launcher {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let child = command.spawn().with_context(|| match recipe.python {
        Some(_) => format!(
            "starting {}, the interpreter of [env.gymnasium] python",
            exe.display()
        ),
        None => format!("starting {}", exe.display()),
    })?;
    info!(role = name, pid = child.id(), restart, "started");
    Ok(child)
}

async fn run(args: Args) -> Result<()> {
    if args.zenoh_config.is_some() && args.bridge_listen.is_empty() && args.connect.is_empty() {
        anyhow::bail!(
            "--zenoh-config configures the zenoh bridge, and this run starts none: add \
             --bridge-listen (the hub) or --connect (an actor host)"
        );
    }
    // The bridge checks its endpoints again, with tls/ as it was built.
    for (flag, endpoints, listening) in [
        ("--bridge-listen", &args.bridge_listen, true),
        ("--connect", &args.connect, false),
    ] {
        for endpoint in endpoints {
            transport::endpoint::check_endpoint(endpoint, listening, true).context(flag)?;
        }
    }
    let ctx = args.role.resolve()?;
    // Before anything of the run is written or opened: a second run of this name must not
    // share its services (the claim dies with this process).
    let claim = RunClaim::acquire(&ctx.run, "launcher")?;
    claim
        .share_with_children()
        .context("sharing the run's claim with its roles")?;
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
    // "auto" threads are decided here, for the run's roles on this machine, and written
    // into the effective config that every role reads.
    if config.learner.threads == config::Threads::Auto {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = config.learner_threads(cores);
        info!(
            threads,
            cores,
            actors = config.run.actors,
            "learner threads: auto (the cores less what the actors and the replay server need)"
        );
        config.learner.threads = config::Threads::Count(threads as u32);
    }
    // Fail before starting anything if the environment cannot be built (e.g. a bad maze);
    // a gymnasium one is built by its Python actors, which check it against the config.
    if config.env.kind == config::EnvKind::Gymnasium {
        envs::describe(&config.env).context("env.gymnasium")?;
    } else {
        envs::make(&config.env).context("env")?;
    }
    // A launch is always a fresh run: an earlier run's files under the same name (its
    // checkpoints, which a restarted role would resume from, and its CSV logs, which this
    // run would append to) are moved aside first, never mixed in and never deleted.
    // (An actor host's directory holds only its own logs: left as it is.)
    if let Some(moved) = args
        .connect
        .is_empty()
        .then(|| set_aside_earlier_run(&ctx.run_path))
        .transpose()?
        .flatten()
    {
        let (count, bytes) = earlier_runs(&ctx.run_path);
        warn!(
            "{} held an earlier run of this name: moved it to {} ({count} earlier run{} of \
             this name kept beside it, {:.1} MB in all)",
            ctx.run_path.display(),
            moved.display(),
            if count == 1 { "" } else { "s" },
            bytes as f64 / 1e6
        );
    }
    // The effective config lives in the run directory: attached actors read the same one.
    let config_path = ctx.run_path.join("config.toml");
    std::fs::write(&config_path, config.to_toml())
        .with_context(|| format!("writing the run's config to {}", config_path.display()))?;
    let log_dir = ctx.run_path.join("logs");
    std::fs::create_dir_all(&log_dir)
        .with_context(|| format!("creating the roles' log directory {}", log_dir.display()))?;
    let bin_dir = match args.bin_dir {
        Some(d) => d,
        None => std::env::current_exe()?
            .parent()
            .context("executable has no directory")?
            .to_path_buf(),
    };
    let common = [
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

    // A gymnasium environment's actors are Python processes.
    let python = config.env.gymnasium.as_ref().map(|g| g.python.clone());
    let recipe = |bin, name: &str, extra: &[&str], restart: &[&str], core| Recipe {
        python: (bin == "actor").then(|| python.clone()).flatten(),
        bin,
        name: name.to_string(),
        args: common
            .iter()
            .cloned()
            .chain(extra.iter().map(|s| s.to_string()))
            .collect(),
        restart_args: restart.iter().map(|s| s.to_string()).collect(),
        core,
    };
    let actor_host = !args.connect.is_empty();
    let mut recipes = Vec::new();
    if !actor_host {
        recipes.push(recipe(
            "replay-server",
            "replay-server",
            &[],
            &["--resume"],
            true,
        ));
        recipes.push(recipe(
            "learner",
            "learner",
            if args.no_train { &["--no-train"] } else { &[] },
            &["--resume"],
            true,
        ));
    }
    let (flag, endpoints) = if actor_host {
        ("--connect", &args.connect)
    } else {
        ("--listen", &args.bridge_listen)
    };
    if !endpoints.is_empty() {
        let mut extra: Vec<String> = endpoints
            .iter()
            .flat_map(|e| [flag.to_string(), e.clone()])
            .collect();
        if let Some(path) = &args.zenoh_config {
            extra.extend(["--zenoh-config".to_string(), path.display().to_string()]);
        }
        let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
        // An actor host is useless without its bridge: there it is a core role.
        recipes.push(recipe("bridge", "bridge", &extra, &[], actor_host));
    }
    for i in 0..config.run.actors {
        let id = (i + 1).to_string();
        recipes.push(recipe(
            "actor",
            &format!("actor-{id}"),
            &["--id", &id],
            &[],
            false,
        ));
    }
    if !args.no_eval && !actor_host {
        recipes.push(recipe(
            "actor",
            "eval",
            &["--id", "0", "--eval"],
            &[],
            false,
        ));
    }
    // Every program is there before the first starts: a missing one (the bridge is built
    // on request) stops the launch before any role runs.
    for recipe in &recipes {
        executable(&bin_dir, recipe)?;
    }
    let mut roles = Vec::new();
    for recipe in recipes {
        roles.push(Role {
            child: Some(spawn(&bin_dir, &recipe, false, &log_dir)?),
            recipe,
            restarts: 0,
            restart_at: None,
        });
    }
    info!(run = %ctx.run, dir = %ctx.run_path.display(), actors = config.run.actors, budget = config.run.env_steps, "cluster running; Ctrl-C stops it");
    if config.run.actors == 0 && !actor_host {
        warn!(
            "no training actors started here (run.actors = 0): no step is taken until actors \
             attach, e.g. deploy/attach-actor.sh --run-dir {} {}",
            config.run.run_dir.display(),
            ctx.run
        );
    }

    let mut progress = CsvWriter::create(&ctx.run_path.join("progress.csv"), "elapsed_s,env_steps,episodes,updates,weight_version,recent_train_success,hard_success,rejected")?
        .mirror_to_tensorboard(
            EventFile::create(&ctx.run_path.join("tb"), "launcher")?,
            "env_steps",
            |column| match column {
                "elapsed_s" | "weight_version" => None,
                "recent_train_success" => Some("charts/train_success_rate".into()),
                "hard_success" => None, // eval/success_rate, from the learner's eval.csv
                name => Some(format!("charts/{name}")),
            },
        )?;
    let started = Instant::now();
    let display = progress::Display::new(config.run.env_steps);
    let mut last_tick = (Instant::now(), 0u64);
    let mut ticker = tokio::time::interval(Duration::from_secs(2));
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let (mut replay, mut learner, mut hard_success) =
        (Default::default(), Default::default(), f32::NAN);
    // Stored steps at the start of the newest evaluation; once the budget is reached, the
    // evaluation the run waits for and until when.
    let mut last_eval_steps = 0u64;
    let mut final_eval: Option<(u64, Instant)> = None;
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
                last_eval_steps = last_eval_steps.max(r.env_steps);
            }
        }
        let r: &wire::ReplayStatus = &replay;
        let l: &wire::LearnerStatus = &learner;
        let (then, steps_then) = last_tick;
        let dt = then.elapsed().as_secs_f64();
        let steps = r.inserted_transitions;
        last_tick = (Instant::now(), steps);
        display.update(&progress::Snapshot {
            env_steps: steps,
            budget: config.run.env_steps,
            episodes: r.inserted_episodes,
            updates: l.updates,
            env_steps_per_s: if dt > 0.0 {
                steps.saturating_sub(steps_then) as f64 / dt
            } else {
                0.0
            },
            updates_per_s: f64::from(l.updates_per_s),
            train_success: r.recent_success,
            hard_success,
            restarts: roles.iter().map(|role| role.restarts).sum(),
            rejected: r.rejected_messages,
        });
        // One reading of the clock for the row and its SPS, which a reader recomputes from it.
        let elapsed = started.elapsed().as_secs_f64();
        progress.row(&[
            format!("{elapsed:.1}"),
            r.inserted_transitions.to_string(),
            r.inserted_episodes.to_string(),
            l.updates.to_string(),
            l.weight_version.to_string(),
            format!("{:.4}", r.recent_success),
            format!("{hard_success:.4}"),
            r.rejected_messages.to_string(),
        ])?;
        // CleanRL's SPS: environment steps per second of wall-clock time since the start.
        if let Some(tb) = progress.tensorboard().filter(|_| elapsed > 0.0) {
            let sps = r.inserted_transitions as f64 / elapsed;
            tb.scalar("charts/SPS", sps as f32, r.inserted_transitions as i64)?;
            tb.flush()?;
        }
        if r.inserted_transitions >= config.run.env_steps {
            let steps = r.inserted_transitions;
            match final_eval {
                None => {
                    let at = final_eval_steps(config.run.env_steps, &config.eval);
                    if at > 0 && last_eval_steps >= at {
                        // The budget's evaluation finished before the budget was noticed.
                        info!(
                            env_steps = steps,
                            evaluation_at = at,
                            "step budget reached; final evaluation reported"
                        );
                        break Ok(());
                    } else if at > last_eval_steps && eval_alive(&mut roles) {
                        info!(
                            env_steps = steps,
                            evaluation_at = at,
                            timeout_s = config.eval.final_timeout_s,
                            "step budget reached; the training actors stop, the evaluation at \
                             the budget finishes"
                        );
                        stop_group(roles.iter_mut().filter(|r| is_training_actor(r)).collect())
                            .await;
                        roles.retain(|r| !is_training_actor(r));
                        let wait = Duration::from_secs_f64(config.eval.final_timeout_s);
                        final_eval = Some((at, Instant::now() + wait));
                    } else {
                        info!(env_steps = steps, "step budget reached");
                        break Ok(());
                    }
                }
                Some((at, _)) if last_eval_steps >= at => {
                    info!(
                        env_steps = steps,
                        evaluation_at = at,
                        "final evaluation reported"
                    );
                    break Ok(());
                }
                Some((at, deadline)) if Instant::now() >= deadline || !eval_alive(&mut roles) => {
                    warn!(
                        evaluation_at = at,
                        last_evaluation_at = last_eval_steps,
                        "stopping without the evaluation at the budget (eval.final_timeout_s \
                         passed or the eval actor is gone)"
                    );
                    break Ok(());
                }
                Some(_) => {}
            }
        }
        if let Err(e) = supervise(&mut roles, &config.run, &bin_dir, &log_dir) {
            break Err(e);
        }
    };
    display.finish();
    stop_all(&mut roles).await;
    drop((replay_status, learner_status, evals));
    let cleaned = transport.cleanup_dead_nodes();
    drop(transport);
    let removed = transport::remove_run_files(&ctx.run);
    info!(cleaned, removed, dir = %ctx.run_path.display(), "run stopped");
    outcome
}

/// Restarts dead roles after their backoff; errors once a core role is past its limit.
fn supervise(
    roles: &mut Vec<Role>,
    run: &config::RunConfig,
    bin_dir: &Path,
    log_dir: &Path,
) -> Result<()> {
    for role in roles.iter_mut() {
        let name = role.recipe.name.clone();
        if let Some(child) = role.child.as_mut() {
            let Some(status) = child.try_wait()? else {
                continue;
            };
            role.child = None;
            if role.restarts >= run.restart_limit {
                let log = log_dir.join(format!("{name}.log"));
                let last_words = last_failure(&log)
                    .map(|line| format!(", its last error: {line}"))
                    .unwrap_or_default();
                let why = format!(
                    "{name} exited ({status}) and was restarted {} times already \
                     (run.restart_limit){last_words}; see {}",
                    role.restarts,
                    log.display()
                );
                if role.recipe.core {
                    bail!(why);
                }
                warn!("{why}; the run continues without it");
                continue;
            }
            let backoff = run.restart_backoff_s * 2f32.powi(role.restarts as i32);
            let backoff = Duration::from_secs_f32(backoff.min(60.0));
            warn!(role = %name, %status, restart = role.restarts + 1, limit = run.restart_limit, backoff_s = backoff.as_secs_f32(), "role died; restarting it");
            role.restart_at = Some(Instant::now() + backoff);
        }
        if role.restart_at.is_some_and(|t| Instant::now() >= t) {
            role.restart_at = None;
            role.restarts += 1;
            role.child = Some(spawn(bin_dir, &role.recipe, true, log_dir)?);
        }
    }
    // Actors given up for good leave the list.
    roles.retain(|r| r.child.is_some() || r.restart_at.is_some() || r.recipe.core);
    Ok(())
}

/// The stored-step count at which the eval actor starts its last round of a run with this
/// budget (it evaluates at every multiple of the interval); 0 when it evaluates never or the
/// launcher is not to wait for it (`eval.final_timeout_s = 0`).
fn final_eval_steps(budget: u64, eval: &config::EvalConfig) -> u64 {
    if eval.final_timeout_s > 0.0 {
        budget / eval.interval_env_steps * eval.interval_env_steps
    } else {
        0
    }
}

fn is_training_actor(role: &Role) -> bool {
    role.recipe.name.starts_with("actor-")
}

/// Whether this launcher's eval actor is running.
fn eval_alive(roles: &mut [Role]) -> bool {
    roles
        .iter_mut()
        .filter(|r| r.recipe.name == "eval")
        .any(|r| {
            r.child
                .as_mut()
                .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
        })
}

/// Renames a non-empty run directory to `<run>.earlier-<unix seconds>` (not a run name:
/// no later run can take it) and makes it anew; returns where the earlier run went.
fn set_aside_earlier_run(run_path: &Path) -> Result<Option<PathBuf>> {
    let context = || format!("setting aside the earlier run in {}", run_path.display());
    if std::fs::read_dir(run_path)
        .with_context(context)?
        .next()
        .is_none()
    {
        return Ok(None);
    }
    let name = run_path.file_name().context("a run directory has a name")?;
    let base = format!(
        "{}.earlier-{}",
        name.to_string_lossy(),
        wire::unix_nanos() / 1_000_000_000
    );
    let mut moved = run_path.with_file_name(&base);
    for n in 1.. {
        if !moved.exists() {
            break;
        }
        moved = run_path.with_file_name(format!("{base}-{n}"));
    }
    std::fs::rename(run_path, &moved).with_context(context)?;
    std::fs::create_dir_all(run_path).with_context(context)?;
    Ok(Some(moved))
}

/// How many earlier runs of this run's name were set aside beside it
/// (`<run>.earlier-*`), and the bytes their files take.
fn earlier_runs(run_path: &Path) -> (usize, u64) {
    fn bytes_under(path: &Path) -> u64 {
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.is_dir() => std::fs::read_dir(path).map_or(0, |entries| {
                entries.flatten().map(|e| bytes_under(&e.path())).sum()
            }),
            Ok(m) => m.len(),
            Err(_) => 0,
        }
    }
    let (Some(parent), Some(name)) = (run_path.parent(), run_path.file_name()) else {
        return (0, 0);
    };
    let prefix = format!("{}.earlier-", name.to_string_lossy());
    let earlier: Vec<PathBuf> = std::fs::read_dir(parent).map_or_else(
        |_| Vec::new(),
        |entries| {
            entries
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path())
                .collect()
        },
    );
    (earlier.len(), earlier.iter().map(|p| bytes_under(p)).sum())
}

/// The line the launcher writes into a role's log before each start.
const START_MARKER: &str = "-- cluster: starting";

/// The `... failed: reason` line the last start of a role wrote to its log (its fatal
/// error), from `failed: ` on; none if it died without one (a signal).
fn last_failure(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    let last_start = text
        .rsplit_once(START_MARKER)
        .map_or(text.as_str(), |(_, t)| t);
    let line = last_start.lines().rev().find(|l| l.contains(" failed: "))?;
    Some(
        line[line.find(" failed: ")? + " failed: ".len()..]
            .trim()
            .to_string(),
    )
}

/// Stops the actors (and a hub's bridge) first and the core roles (replay server, learner;
/// an actor host's bridge) after them, so that every episode an actor finished reaches the
/// replay server: SIGTERM to each group, then SIGKILL whatever has not exited after 10 s.
async fn stop_all(roles: &mut [Role]) {
    for core in [false, true] {
        stop_group(roles.iter_mut().filter(|r| r.recipe.core == core).collect()).await;
    }
}

async fn stop_group(mut roles: Vec<&mut Role>) {
    for role in roles.iter() {
        if let Some(pid) = role.child.as_ref().and_then(Child::id) {
            // SAFETY: plain syscall on a pid we spawned and have not reaped.
            unsafe { libc::kill(pid as i32, libc::SIGTERM) };
        }
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for role in roles.iter_mut() {
        let Some(child) = role.child.as_mut() else {
            continue;
        };
        let name = &role.recipe.name;
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, child.wait()).await {
            Ok(Ok(status)) => info!(role = %name, %status, "stopped"),
            _ => {
                warn!(role = %name, "did not stop in time; killing it");
                let _ = child.kill().await;
            }
        }
    }
}
