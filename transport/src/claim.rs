//! A run claims its name on this machine before it creates any service: two runs of one
//! name would otherwise share every channel (and one's clean-up would remove the other's
//! shared memory). The claim is an exclusive `flock` on a file in the iceoryx2 directory,
//! so it dies with its holder: a stale claim (its holder killed) is simply taken over.
//!
//! The launcher holds the claim for its whole run and tells its roles so
//! ([`OWNER_ENV`]); its roles inherit the lock's file ([`RunClaim::share_with_children`]),
//! so a launcher killed outright leaves the name claimed until the last of its roles has
//! stopped (they write their final checkpoints into the run's directory first). The
//! replay server, the one role every run has exactly one of, claims the run itself when it
//! was started alone. Learners and actors join a run and claim nothing
//! (actors attach to a running cluster by design).

use config::RunName;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::PathBuf;

/// Set by the launcher for its roles: its pid, the holder of the run's claim.
pub const OWNER_ENV: &str = "GCRL_RUN_OWNER";

/// Where claims live: beside the run's iceoryx2 files (one iceoryx2 domain per machine).
const CLAIM_DIR: &str = "/tmp/iceoryx2";

#[derive(Debug, thiserror::Error)]
pub enum ClaimError {
    #[error(
        "run `{run}` is already running on this machine: {holder} holds its claim \
         ({path}); stop that run or choose another --run name"
    )]
    Held {
        run: String,
        holder: String,
        path: PathBuf,
    },
    #[error("cannot claim run `{run}` ({path}): {cause}")]
    Io {
        run: String,
        path: PathBuf,
        cause: std::io::Error,
    },
}

/// The held claim; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct RunClaim {
    _file: File,
}

fn claim_path(run: &RunName) -> PathBuf {
    // Not the run's iceoryx2 file prefix: clean-ups that remove a run's files must not
    // remove a held claim.
    PathBuf::from(CLAIM_DIR).join(format!("gcrl-claim-{}.lock", run.as_str()))
}

impl RunClaim {
    /// Claims `run` for this process, described as `role` in the error another claimant
    /// sees ("launcher", "replay-server").
    pub fn acquire(run: &RunName, role: &str) -> Result<Self, ClaimError> {
        let path = claim_path(run);
        let io = |source| ClaimError::Io {
            run: run.to_string(),
            path: path.clone(),
            cause: source,
        };
        std::fs::create_dir_all(CLAIM_DIR).map_err(io)?;
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                return Err(ClaimError::Held {
                    run: run.to_string(),
                    holder: holder_of(&mut file),
                    path,
                })
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).map_err(io)?;
        writeln!(file, "{role} pid {}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(Self { _file: file })
    }

    /// Lets the processes this one starts from now on hold the claim with it: the lock's
    /// file stays open in them (no close-on-exec), and an `flock` lasts while any process
    /// holds its file open.
    pub fn share_with_children(&self) -> std::io::Result<()> {
        use std::os::fd::AsRawFd;
        let fd = self._file.as_raw_fd();
        // SAFETY: fcntl on a descriptor this value owns; F_GETFD / F_SETFD read and set
        // its flags only.
        let ok = unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFD);
            flags >= 0 && libc::fcntl(fd, libc::F_SETFD, flags & !libc::FD_CLOEXEC) == 0
        };
        if ok {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }

    /// A role's claim: none when the launcher named by [`OWNER_ENV`] holds the run's claim
    /// (its own roles, restarts included), else [`Self::acquire`].
    pub fn acquire_unless_owned(run: &RunName, role: &str) -> Result<Option<Self>, ClaimError> {
        if let Ok(owner) = std::env::var(OWNER_ENV) {
            let mut file = File::open(claim_path(run)).ok();
            let holder = file.as_mut().map(holder_of).unwrap_or_default();
            if holder.ends_with(&format!(" pid {owner}")) && Self::is_held(run) {
                return Ok(None);
            }
        }
        Self::acquire(run, role).map(Some)
    }

    /// Whether some process holds `run`'s claim now.
    pub fn is_held(run: &RunName) -> bool {
        let Ok(file) = File::open(claim_path(run)) else {
            return false;
        };
        match file.try_lock_shared() {
            Ok(()) => {
                let _ = file.unlock();
                false
            }
            Err(_) => true,
        }
    }
}

/// "ROLE pid N" as the holder wrote it (or a placeholder while it is being written).
fn holder_of(file: &mut File) -> String {
    let mut text = String::new();
    let _ = file.rewind().and_then(|()| file.read_to_string(&mut text));
    match text.trim() {
        "" => "another process".to_string(),
        t => {
            let pid = t.rsplit_once(" pid ").map(|(_, pid)| pid.trim());
            let gone = pid.is_some_and(|pid| !std::path::Path::new("/proc").join(pid).exists());
            if gone {
                format!("{t} (exited: the roles it started still hold the claim while they stop; try again in a few seconds)")
            } else {
                t.to_string()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(name: &str) -> RunName {
        RunName::new(&format!("{name}-{}", std::process::id())).unwrap()
    }

    #[test]
    fn a_shared_claim_lasts_while_a_child_lives_and_names_a_dead_holder() {
        let r = run("claim-shared");
        let claim = RunClaim::acquire(&r, "launcher").unwrap();
        claim.share_with_children().unwrap();
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        // The holder exits (here: lets go of its own descriptor) and names a dead pid.
        drop(claim);
        std::fs::write(claim_path(&r), "launcher pid 999999999\n").unwrap();
        let err = RunClaim::acquire(&r, "launcher").unwrap_err().to_string();
        assert!(
            err.contains("already running") && err.contains("exited"),
            "{err}"
        );
        child.kill().unwrap();
        child.wait().unwrap();
        let again = RunClaim::acquire(&r, "launcher").expect("free once the child is gone");
        drop(again);
        let _ = std::fs::remove_file(claim_path(&r));
    }

    #[test]
    fn a_second_claim_names_the_holder_and_a_released_one_is_taken_over() {
        let r = run("claim-test");
        let first = RunClaim::acquire(&r, "launcher").unwrap();
        assert!(RunClaim::is_held(&r));
        let err = RunClaim::acquire(&r, "launcher").unwrap_err().to_string();
        let me = format!("launcher pid {}", std::process::id());
        assert!(
            err.contains(&me) && err.contains("already running"),
            "{err}"
        );
        drop(first);
        // Released: at once, or once a process another test forks in these microseconds
        // (which holds a copy of every descriptor until its exec) has exec'd.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
        while RunClaim::is_held(&r) {
            assert!(
                std::time::Instant::now() < deadline,
                "a dropped claim is still held"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let again = RunClaim::acquire(&r, "replay-server").unwrap();
        drop(again);
        let _ = std::fs::remove_file(claim_path(&r));
    }

    #[test]
    fn other_runs_are_not_affected() {
        let (a, b) = (run("claim-a"), run("claim-b"));
        let _ca = RunClaim::acquire(&a, "launcher").unwrap();
        let _cb = RunClaim::acquire(&b, "launcher").unwrap();
        let _ = std::fs::remove_file(claim_path(&a));
        let _ = std::fs::remove_file(claim_path(&b));
    }
}
