//! What every role binary does the same way: command-line arguments naming the config and
//! the run, logging through `tracing`, and a shutdown flag set by SIGINT / SIGTERM.

use config::{ConfigError, ExperimentConfig, RunName, RunNameError};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Clone, clap::Args)]
pub struct RoleArgs {
    /// Experiment config (TOML) shared by every role of the run.
    #[arg(long)]
    pub config: PathBuf,
    /// Run name (overrides `run.name` of the config); roles with the same name form a cluster.
    #[arg(long)]
    pub run: Option<String>,
    /// Directory holding `<run>/` (overrides `run.run_dir`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum RoleError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("--run: {0}")]
    RunName(RunNameError),
    #[error("cannot create run directory {path}: {cause}")]
    RunDir {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
}

/// The resolved context of a role: its config, run name and run directory (created).
pub struct RoleContext {
    pub config: ExperimentConfig,
    pub run: RunName,
    pub run_path: PathBuf,
}

impl RoleArgs {
    pub fn resolve(&self) -> Result<RoleContext, RoleError> {
        let mut config = ExperimentConfig::from_file(&self.config)?;
        if let Some(name) = &self.run {
            config.run.name = name.clone();
        }
        if let Some(dir) = &self.run_dir {
            config.run.run_dir = dir.clone();
        }
        let run = RunName::new(&config.run.name).map_err(RoleError::RunName)?;
        let run_path = config.run.run_dir.join(run.as_str());
        std::fs::create_dir_all(&run_path).map_err(|source| RoleError::RunDir {
            path: run_path.clone(),
            cause: source,
        })?;
        Ok(RoleContext {
            config,
            run,
            run_path,
        })
    }
}

/// The log filter `RUST_LOG` asks for (default `info`). One that does not parse is named
/// on stderr, and `info` is used.
pub fn log_filter() -> tracing_subscriber::EnvFilter {
    let info = || tracing_subscriber::EnvFilter::new("info");
    match std::env::var("RUST_LOG") {
        Ok(text) => tracing_subscriber::EnvFilter::try_new(&text).unwrap_or_else(|e| {
            eprintln!("warning: RUST_LOG=`{text}` is not a log filter ({e}); logging at info");
            info()
        }),
        Err(_) => info(),
    }
}

/// Reports a role's fatal error and exits with status 1: as an error event, or straight on
/// stderr where `RUST_LOG` turned error events off (a run's last words are never filtered).
pub fn exit_failed(role: &str, error: &dyn std::fmt::Display) -> ! {
    if tracing::enabled!(tracing::Level::ERROR) {
        tracing::error!("{role} failed: {error}");
    } else {
        eprintln!("{role} failed: {error}");
    }
    std::process::exit(1)
}

/// Logs to stderr; `RUST_LOG` filters (default `info`).
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(log_filter())
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// The process's stop request: one flag per process, so that what blocks inside the
/// transport (a send on a lossless channel whose receiver does not drain) sees it too.
static STOP: std::sync::LazyLock<Arc<AtomicBool>> =
    std::sync::LazyLock::new(|| Arc::new(AtomicBool::new(false)));

/// The process's stop flag, cleared (a role run again in the same process, as the Python
/// actor may be, starts unstopped) and from now on set by SIGINT or SIGTERM (a role may
/// also set it itself to stop).
pub fn shutdown_flag() -> Result<Arc<AtomicBool>, RoleError> {
    STOP.store(false, Ordering::Relaxed);
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&STOP)).map_err(RoleError::Signals)?;
    }
    Ok(Arc::clone(&STOP))
}

/// Whether the process's stop flag ([`shutdown_flag`]) is set.
pub fn stop_requested() -> bool {
    stopping(&STOP)
}

pub fn stopping(flag: &AtomicBool) -> bool {
    flag.load(Ordering::Relaxed)
}

/// How long a role's loop sleeps after a round with nothing to do: the shortest sleep after a
/// round with work, doubled with each idle round after it up to `longest`.
///
/// A loop that polls at a fixed short interval wakes that often even while nothing comes:
/// the replay server, polling every 100 us on a 2-core cluster, woke 5,300 times a second
/// and preempted a learner thread about as often (its two-thread team then waits at the
/// next join for the preempted half).
#[derive(Debug)]
pub struct IdleBackoff {
    shortest: Duration,
    longest: Duration,
    next: Duration,
}

impl IdleBackoff {
    pub fn new(shortest: Duration, longest: Duration) -> Self {
        Self {
            shortest,
            longest: longest.max(shortest),
            next: shortest,
        }
    }

    /// Call after each round: sleeps when it had no work, and returns the time slept.
    pub fn after_round(&mut self, busy: bool) -> Duration {
        if busy {
            self.next = self.shortest;
            return Duration::ZERO;
        }
        let slept = self.next;
        std::thread::sleep(slept);
        self.next = (self.next * 2).min(self.longest);
        slept
    }
}

/// A CSV row whose column names sit next to their values: the header comes from the names.
pub trait CsvRow {
    fn columns(&self) -> Vec<(&'static str, String)>;
}

/// Appends rows to a CSV file, writing the header when the file is new; optionally mirrors
/// each row's numeric columns to a TensorBoard event file.
pub struct CsvWriter {
    file: std::io::BufWriter<std::fs::File>,
    /// The header's names, for files made with [`CsvWriter::create_for`].
    names: Vec<&'static str>,
    /// The header's columns.
    header: Vec<String>,
    mirror: Option<TensorboardMirror>,
}

/// Where a CSV file's columns go in TensorBoard: the step is one column's value, and each
/// column with a tag becomes that tag's scalar (non-numeric and empty fields are skipped).
struct TensorboardMirror {
    file: crate::tensorboard::EventFile,
    step: usize,
    tags: Vec<Option<String>>,
}

impl CsvWriter {
    /// Appends to `path`, writing `header` first when the file is new or empty. An existing
    /// file with other columns (a run resumed by another version) is an error, never mixed.
    pub fn create(path: &std::path::Path, header: &str) -> std::io::Result<Self> {
        Self::open(path, header).map_err(|e| crate::io_error_at(path, e))
    }

    fn open(path: &std::path::Path, header: &str) -> std::io::Result<Self> {
        use std::io::{BufRead, Write};
        let existing = match std::fs::File::open(path) {
            Ok(f) => {
                let mut first = String::new();
                std::io::BufReader::new(f).read_line(&mut first)?;
                Some(first.trim_end().to_string())
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(e),
        };
        let fresh = existing.as_deref().is_none_or(str::is_empty);
        if let Some(found) = existing.filter(|h| !h.is_empty() && h != header) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "has the columns `{found}`, this version writes `{header}`: move it \
                     aside to resume the run"
                ),
            ));
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        let mut file = std::io::BufWriter::new(file);
        if fresh {
            writeln!(file, "{header}")?;
        }
        Ok(Self {
            file,
            names: Vec::new(),
            header: header.split(',').map(str::to_string).collect(),
            mirror: None,
        })
    }

    /// Also writes every row to `file` as scalars: the step is the value of column `step`,
    /// and column `name` goes to tag `tag(name)` where that is `Some`.
    pub fn mirror_to_tensorboard(
        mut self,
        file: crate::tensorboard::EventFile,
        step: &str,
        tag: impl Fn(&str) -> Option<String>,
    ) -> std::io::Result<Self> {
        let step = self.header.iter().position(|n| n == step).ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("no column `{step}` in {}", self.header.join(",")),
            )
        })?;
        let tags = self
            .header
            .iter()
            .enumerate()
            .map(|(i, n)| if i == step { None } else { tag(n) })
            .collect();
        self.mirror = Some(TensorboardMirror { file, step, tags });
        Ok(self)
    }

    /// The TensorBoard file rows are mirrored to, for scalars no column holds.
    pub fn tensorboard(&mut self) -> Option<&mut crate::tensorboard::EventFile> {
        self.mirror.as_mut().map(|m| &mut m.file)
    }

    /// A file whose header is the column names of `example` (any row of the kind written).
    pub fn create_for(path: &std::path::Path, example: &impl CsvRow) -> std::io::Result<Self> {
        let names: Vec<_> = example.columns().into_iter().map(|(n, _)| n).collect();
        let mut writer = Self::create(path, &names.join(","))?;
        writer.names = names;
        Ok(writer)
    }

    /// Appends `row`, whose columns must be those of the header.
    pub fn write(&mut self, row: &impl CsvRow) -> std::io::Result<()> {
        let (names, values): (Vec<_>, Vec<_>) = row.columns().into_iter().unzip();
        debug_assert_eq!(names, self.names, "a row's columns must match the header");
        self.row(&values)
    }

    pub fn row(&mut self, fields: &[String]) -> std::io::Result<()> {
        use std::io::Write;
        writeln!(self.file, "{}", fields.join(","))?;
        self.file.flush()?;
        if let Some(m) = self.mirror.as_mut() {
            let number = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok());
            let Some(step) = number(m.step).filter(|s| s.is_finite()) else {
                return Ok(());
            };
            for (i, tag) in m.tags.iter().enumerate() {
                if let (Some(tag), Some(v)) = (tag, number(i).filter(|v| v.is_finite())) {
                    m.file.scalar(tag, v as f32, step as i64)?;
                }
            }
            m.file.flush()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{CsvWriter, Duration, IdleBackoff};

    #[test]
    fn idle_backoff_doubles_while_idle_and_restarts_after_work() {
        let us = Duration::from_micros;
        let mut b = IdleBackoff::new(us(50), us(400));
        let slept: Vec<_> = (0..5).map(|_| b.after_round(false)).collect();
        assert_eq!(slept, [us(50), us(100), us(200), us(400), us(400)]);
        assert_eq!(b.after_round(true), Duration::ZERO);
        assert_eq!(b.after_round(false), us(50));
    }

    #[test]
    fn a_csv_is_resumed_only_with_its_own_columns() {
        let dir = std::env::temp_dir().join(format!("csv-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.csv");
        std::fs::write(&path, "").unwrap();
        let row = |w: &mut CsvWriter, v: &str| w.row(&[v.to_string(), v.to_string()]).unwrap();
        // An empty file is a new one; reopening with the same columns appends.
        row(&mut CsvWriter::create(&path, "a,b").unwrap(), "1");
        row(&mut CsvWriter::create(&path, "a,b").unwrap(), "2");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n1,1\n2,2\n");
        let err = CsvWriter::create(&path, "a,b,c")
            .err()
            .expect("other columns");
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidData);
        assert!(
            err.to_string().contains("`a,b`") && err.to_string().contains("`a,b,c`"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n1,1\n2,2\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
