//! File access for experiments and sweeps: bounded reads of regular files only, atomic writes
//! that reach the disk (the file and then its directory are synced), and errors that always
//! carry the path.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};

/// The largest experiment or sweep file read \[bytes\] (1 MiB: the shipped files are under 4 KiB).
pub const TOML_LIMIT: u64 = 1 << 20;
/// The largest results CSV read back \[bytes\] (64 MiB: a full grid of
/// [`MAX_GRID_POINTS`](super::limits::MAX_GRID_POINTS) rows is under 20 MiB).
pub const CSV_LIMIT: u64 = 64 << 20;

/// A file operation that failed, with the path it failed on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileError {
    /// The file or directory.
    pub path: PathBuf,
    /// What was being done (`read`, `write`, `create directory`, ...).
    pub action: &'static str,
    /// Why it failed.
    pub message: String,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: cannot {}: {}",
            self.path.display(),
            self.action,
            self.message
        )
    }
}

impl std::error::Error for FileError {}

impl FileError {
    fn new(path: &Path, action: &'static str, message: impl fmt::Display) -> Self {
        Self {
            path: path.to_path_buf(),
            action,
            message: message.to_string(),
        }
    }
}

/// What a path is, for "not a regular file" messages.
fn kind(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_block_device() || t.is_char_device() {
            return "a device";
        }
    }
    "not a plain file"
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / f64::from(1u32 << 20))
}

/// Opens for reading without blocking on a FIFO swapped in after the type check.
fn open_for_read(path: &Path) -> std::io::Result<File> {
    let mut o = OpenOptions::new();
    o.read(true);
    #[cfg(all(
        target_os = "linux",
        any(
            target_arch = "x86_64",
            target_arch = "aarch64",
            target_arch = "riscv64"
        )
    ))]
    {
        use std::os::unix::fs::OpenOptionsExt as _;
        const O_NONBLOCK: i32 = 0o4000;
        o.custom_flags(O_NONBLOCK);
    }
    o.open(path)
}

/// Reads a UTF-8 text file of at most `limit` bytes. Refuses anything but a regular file (a
/// directory, a FIFO that would block forever, a device that never ends) and a larger file,
/// before reading it.
pub fn read_text(path: &Path, limit: u64) -> Result<String, FileError> {
    let err = |m: String| FileError::new(path, "read", m);
    let check = |meta: &std::fs::Metadata| {
        if !meta.is_file() {
            return Err(err(format!("not a regular file ({})", kind(meta))));
        }
        if meta.len() > limit {
            return Err(err(format!(
                "{} bytes, more than the {} limit",
                meta.len(),
                mib(limit)
            )));
        }
        Ok(())
    };
    check(&std::fs::metadata(path).map_err(|e| err(e.to_string()))?)?;
    let file = open_for_read(path).map_err(|e| err(e.to_string()))?;
    check(&file.metadata().map_err(|e| err(e.to_string()))?)?;
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(e.to_string()))?;
    if bytes.len() as u64 > limit {
        return Err(err(format!(
            "grew past the {} limit while read",
            mib(limit)
        )));
    }
    String::from_utf8(bytes).map_err(|e| err(format!("not UTF-8 text ({e})")))
}

/// Like [`read_text`], but a missing file is `None`.
pub fn read_text_if_present(path: &Path, limit: u64) -> Result<Option<String>, FileError> {
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        _ => read_text(path, limit).map(Some),
    }
}

/// `create_dir_all`, with the path in the error.
pub fn create_dir(path: &Path) -> Result<(), FileError> {
    std::fs::create_dir_all(path).map_err(|e| FileError::new(path, "create directory", e))
}

/// The steps of [`write_atomically`], in order (observable for tests).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// The bytes are in `path.tmp`.
    WriteTemp,
    /// `path.tmp` is on the disk.
    SyncTemp,
    /// `path.tmp` is renamed to `path`.
    Rename,
    /// The directory entry of the rename is on the disk.
    SyncDir,
}

/// Writes `bytes` to `path` through `path.tmp` and a rename (atomic on one file system), then
/// syncs the directory so that the rename itself survives a power loss.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    write_atomically_observed(path, bytes, &mut |_| {})
}

/// [`write_atomically`], reporting each completed [`Step`] to `observe`.
pub fn write_atomically_observed(
    path: &Path,
    bytes: &[u8],
    observe: &mut dyn FnMut(Step),
) -> Result<(), FileError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let mut f = File::create(&tmp).map_err(|e| FileError::new(&tmp, "create", e))?;
    f.write_all(bytes)
        .map_err(|e| FileError::new(&tmp, "write", e))?;
    observe(Step::WriteTemp);
    f.sync_all().map_err(|e| FileError::new(&tmp, "sync", e))?;
    drop(f);
    observe(Step::SyncTemp);
    std::fs::rename(&tmp, path).map_err(|e| {
        FileError::new(
            path,
            "replace",
            format!("rename from {}: {e}", tmp.display()),
        )
    })?;
    observe(Step::Rename);
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    sync_dir(dir)?;
    observe(Step::SyncDir);
    Ok(())
}

/// Draws the plots `<stem>.png` and `<stem>.svg` ([`crate::plot::render`]), with the stem in the
/// error (the plotting backend's errors do not name the file).
pub fn draw(fig: &impl crate::plot::Figure, stem: &Path) -> Result<Vec<PathBuf>, FileError> {
    crate::plot::render(fig, stem)
        .map_err(|e| FileError::new(&stem.with_extension("png"), "draw the plot", e))
}

/// Appends `text` to `path` (created if missing) and syncs it.
pub fn append(path: &Path, text: &str) -> Result<(), FileError> {
    let mut f = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| FileError::new(path, "open for append", e))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.sync_all())
        .map_err(|e| FileError::new(path, "append", e))
}

/// Makes a directory's entries durable (a no-op where directories cannot be opened).
fn sync_dir(dir: &Path) -> Result<(), FileError> {
    #[cfg(unix)]
    {
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| FileError::new(dir, "sync directory", e))
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mppi-sim-files-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn atomic_write_syncs_the_file_renames_then_syncs_the_directory() {
        let dir = scratch("atomic");
        let p = dir.join("x.csv");
        let mut steps = Vec::new();
        write_atomically_observed(&p, b"a\n", &mut |s| steps.push(s)).unwrap();
        assert_eq!(
            steps,
            [Step::WriteTemp, Step::SyncTemp, Step::Rename, Step::SyncDir]
        );
        write_atomically(&p, b"b\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "b\n");
        assert!(!dir.join("x.csv.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn reads_are_bounded_and_regular_files_only_and_errors_name_the_path() {
        let dir = scratch("read");
        let p = dir.join("a.toml");
        std::fs::write(&p, "x = 1\n").unwrap();
        assert_eq!(read_text(&p, 6).unwrap(), "x = 1\n");
        let err = read_text(&p, 5).unwrap_err();
        assert!(err.to_string().contains("a.toml") && err.message.contains("limit"));
        let err = read_text(&dir, 100).unwrap_err();
        assert!(err.message.contains("a directory"), "{err}");
        let missing = dir.join("none.toml");
        assert!(
            read_text(&missing, 9)
                .unwrap_err()
                .to_string()
                .contains("none.toml")
        );
        assert_eq!(read_text_if_present(&missing, 9).unwrap(), None);
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(read_text(&p, 9).unwrap_err().message.contains("UTF-8"));
        let blocked = p.join("sub");
        assert!(
            create_dir(&blocked)
                .unwrap_err()
                .to_string()
                .contains("sub")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
