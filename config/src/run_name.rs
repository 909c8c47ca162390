//! Run names scope every shared resource of a run: service names and shared-memory file
//! prefixes both carry it, so two runs on one machine never see each other.

use std::fmt;

/// Longest accepted run name; keeps iceoryx2 file names well below their limits.
pub const MAX_RUN_NAME_LEN: usize = 48;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RunNameError {
    #[error("run name is empty")]
    Empty,
    #[error("run name `{0}` is longer than {MAX_RUN_NAME_LEN} characters")]
    TooLong(String),
    #[error("run name `{0}` may only contain ASCII letters, digits, '-' and '_'")]
    BadCharacter(String),
}

/// A validated run name (`[A-Za-z0-9_-]{1,48}`).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunName(String);

impl RunName {
    pub fn new(name: &str) -> Result<Self, RunNameError> {
        if name.is_empty() {
            return Err(RunNameError::Empty);
        }
        if name.len() > MAX_RUN_NAME_LEN {
            return Err(RunNameError::TooLong(name.to_string()));
        }
        if !name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            return Err(RunNameError::BadCharacter(name.to_string()));
        }
        Ok(Self(name.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// A stable 64-bit id of the run (FNV-1a of the name), carried in every message header
    /// so that a message from another run is rejected even if it reached us.
    pub fn id(&self) -> u64 {
        self.0.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    /// Prefix of every shared-memory and lock file iceoryx2 creates for this run.
    pub fn file_prefix(&self) -> String {
        format!("iox2_gcrl_{}_", self.0)
    }

    /// Full service name of one of the run's channels.
    pub fn service(&self, channel: &str) -> String {
        format!("gcrl/{}/{}", self.0, channel)
    }
}

impl fmt::Display for RunName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_simple_names_and_rejects_others() {
        assert!(RunName::new("point-u_sac-1").is_ok());
        assert_eq!(RunName::new(""), Err(RunNameError::Empty));
        assert!(matches!(
            RunName::new("a/b"),
            Err(RunNameError::BadCharacter(_))
        ));
        assert!(matches!(
            RunName::new(&"x".repeat(49)),
            Err(RunNameError::TooLong(_))
        ));
    }

    #[test]
    fn different_runs_have_different_ids_and_names() {
        let a = RunName::new("a").unwrap();
        let b = RunName::new("b").unwrap();
        assert_ne!(a.id(), b.id());
        assert_ne!(a.service("episodes"), b.service("episodes"));
        assert_ne!(a.file_prefix(), b.file_prefix());
    }
}
