//! Files written whole or not at all: the run folder's files, checkpoints and pictures
//! all go through [`write_atomic_with`].

use std::io::Write;
use std::path::{Path, PathBuf};

/// A failed atomic write: the path that failed (the file, or its folder when the rename
/// could not be made durable) and the cause.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct AtomicWriteError {
    /// The file written, or its folder.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

/// Streams `write`'s output to `path` atomically: into `path` with the extension `tmp`,
/// flushed and fsynced, renamed over `path`, and the folder fsynced, so that once this
/// returns the new file survives a crash, and until then the old one is intact. On any
/// failure (a full disk, say) the temporary file is removed and the error names `path`.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), AtomicWriteError> {
    let failed = |source| AtomicWriteError {
        path: path.to_path_buf(),
        source,
    };
    let tmp = path.with_extension("tmp");
    let written = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 16, file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(failed(e));
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(failed(e));
    }
    sync_parent(path)
}

/// Fsyncs the folder holding `path`, so that a rename into it is durable.
pub fn sync_parent(path: &Path) -> Result<(), AtomicWriteError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| AtomicWriteError {
            path: dir.to_path_buf(),
            source,
        })
}
