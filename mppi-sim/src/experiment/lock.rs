//! The lock of a sweep's output directory: `mppi-sim.lock`, created with `create_new` (O_EXCL,
//! so exactly one of two racing sweeps gets it), holding the holder's pid, host, command and
//! start time, and removed when the holder is done. A lock left by a process that is no longer
//! alive on this host is stale and taken over, with a note saying so.

use std::fmt;
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::files::{FileError, read_text};

/// The lock file's name inside the output directory.
pub const LOCK_FILE: &str = "mppi-sim.lock";

/// Why the directory could not be locked.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LockError {
    /// Another process holds it.
    Held {
        /// The lock file.
        path: PathBuf,
        /// Who holds it (`pid 12 on host h, command ..., since ...`).
        holder: String,
    },
    /// The lock file could not be created or read.
    File(FileError),
}

impl fmt::Display for LockError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Held { path, holder } => write!(
                f,
                "{} is locked by another run: {holder}; wait for it, or remove the lock file if \
                 that process is gone",
                path.display()
            ),
            Self::File(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for LockError {}

/// The holder as recorded in a lock file.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Holder {
    pid: Option<u32>,
    host: String,
    command: String,
    since: String,
}

impl Holder {
    fn me() -> Self {
        let since = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        Self {
            pid: Some(std::process::id()),
            host: hostname(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            since: format!("unix time {since}"),
        }
    }

    fn parse(text: &str) -> Self {
        let field = |key: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(key)?.strip_prefix(' '))
                .map(|v| v.trim().to_string())
                .unwrap_or_default()
        };
        Self {
            pid: field("pid").parse().ok(),
            host: field("host"),
            command: field("command"),
            since: field("since"),
        }
    }

    fn text(&self) -> String {
        format!(
            "pid {}\nhost {}\ncommand {}\nsince {}\n",
            self.pid.unwrap_or(0),
            self.host,
            self.command,
            self.since
        )
    }

    fn describe(&self) -> String {
        let pid = self
            .pid
            .map_or("an unreadable pid".into(), |p| format!("pid {p}"));
        let mut s = format!("{pid} on host {}", self.host);
        if !self.command.is_empty() {
            s.push_str(&format!(", command `{}`", self.command));
        }
        if !self.since.is_empty() {
            s.push_str(&format!(", since {}", self.since));
        }
        s
    }

    /// Known to be gone: recorded on this host, with a pid that no longer runs. Anything less
    /// certain (another host, an unreadable file, no `/proc`) counts as alive.
    fn is_stale(&self) -> bool {
        let Some(pid) = self.pid else { return false };
        self.host == hostname()
            && Path::new("/proc/self").exists()
            && !Path::new(&format!("/proc/{pid}")).exists()
    }
}

/// This machine's name (`/proc/sys/kernel/hostname`, at most 64 bytes on Linux; else
/// `$HOSTNAME`).
fn hostname() -> String {
    read_text(Path::new("/proc/sys/kernel/hostname"), 4096)
        .map(|s| s.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown".into())
}

/// A held lock; dropping it removes the lock file.
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
    /// Set when a stale lock was taken over: whose it was.
    pub took_over: Option<String>,
}

impl DirLock {
    /// Locks `dir` (which must exist).
    pub fn acquire(dir: &Path) -> Result<Self, LockError> {
        let path = dir.join(LOCK_FILE);
        let mut took_over = None;
        // Two passes: the second after removing a stale lock (or one that vanished meanwhile).
        for _ in 0..2 {
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    f.write_all(Holder::me().text().as_bytes())
                        .and_then(|()| f.sync_all())
                        .map_err(|e| {
                            LockError::File(FileError {
                                path: path.clone(),
                                action: "write",
                                message: e.to_string(),
                            })
                        })?;
                    return Ok(Self { path, took_over });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = match read_text(&path, 4096) {
                        Ok(text) => Holder::parse(&text),
                        Err(_) if !path.exists() => continue,
                        Err(e) => return Err(LockError::File(e)),
                    };
                    if took_over.is_some() || !holder.is_stale() {
                        return Err(LockError::Held {
                            path,
                            holder: holder.describe(),
                        });
                    }
                    std::fs::remove_file(&path).map_err(|e| {
                        LockError::File(FileError {
                            path: path.clone(),
                            action: "remove the stale lock",
                            message: e.to_string(),
                        })
                    })?;
                    took_over = Some(holder.describe());
                }
                Err(e) => {
                    return Err(LockError::File(FileError {
                        path,
                        action: "create",
                        message: e.to_string(),
                    }));
                }
            }
        }
        Err(LockError::Held {
            path,
            holder: "a process that keeps re-creating it".into(),
        })
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_at_a_time_and_the_lock_goes_with_it() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let first = DirLock::acquire(&dir).unwrap();
        assert_eq!(first.took_over, None);
        let text = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap();
        assert!(
            text.starts_with(&format!("pid {}\n", std::process::id())),
            "{text}"
        );
        let err = DirLock::acquire(&dir).unwrap_err().to_string();
        assert!(
            err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        drop(first);
        assert!(!dir.join(LOCK_FILE).exists());
        let again = DirLock::acquire(&dir).unwrap();
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_lock_of_another_host_or_without_a_pid_is_never_stale() {
        let other = Holder::parse("pid 4194305\nhost not-this-one\ncommand x\n");
        assert!(!other.is_stale());
        assert!(!Holder::parse("garbage").is_stale());
        let me = Holder::parse(&Holder::me().text());
        assert_eq!(me.pid, Some(std::process::id()));
        assert!(!me.is_stale(), "a live process is not stale");
    }
}
