//! Saving without losing: every file salon writes goes to a temporary file beside its
//! destination, is synced to disk, and is renamed over the destination (then the folder is
//! synced). A writer killed, or a disk that fills, at any moment leaves either the old file or
//! the new one, never half of one; a failed save removes its temporary file.

use crate::error::{IoError, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written; [`AtomicFile::commit`] puts it in place. Dropped uncommitted (an error
/// on the way), it removes its temporary file and the destination is untouched.
pub struct AtomicFile {
    destination: PathBuf,
    temporary: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `destination` (its folder must exist).
    pub fn create(destination: &Path) -> Result<AtomicFile> {
        let name = destination.file_name().ok_or_else(|| IoError::Invalid {
            field: "output path".into(),
            reason: format!("{} names no file", destination.display()),
        })?;
        // Hidden, beside the destination (a rename is atomic only within one file system), and
        // unique to this process so that two writers cannot interleave their bytes.
        let temporary =
            destination.with_file_name(format!(".{}.{}.partial", name.to_string_lossy(), std::process::id()));
        let file = File::create(&temporary).map_err(|source| write_error(&temporary, source))?;
        Ok(AtomicFile {
            destination: destination.to_path_buf(),
            temporary,
            writer: Some(BufWriter::with_capacity(1 << 16, file)),
        })
    }

    /// Flushes, syncs and renames the file into place, then syncs the folder so that the rename
    /// itself survives a power cut.
    pub fn commit(mut self) -> Result<()> {
        let writer = self.writer.take().expect("an AtomicFile is committed once");
        let file = writer.into_inner().map_err(|e| write_error(&self.temporary, e.into_error()))?;
        file.sync_all().map_err(|source| write_error(&self.temporary, source))?;
        drop(file);
        std::fs::rename(&self.temporary, &self.destination).map_err(|source| write_error(&self.destination, source))?;
        let folder = match self.destination.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        // Not every platform can open a folder to sync it; the data itself is already synced.
        if let Ok(dir) = File::open(&folder) {
            let _ = dir.sync_all();
        }
        Ok(())
    }

    /// Where the bytes go until the commit.
    pub fn temporary_path(&self) -> &Path {
        &self.temporary
    }
}

impl Write for AtomicFile {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.writer.as_mut().expect("not yet committed").write(bytes)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer.as_mut().expect("not yet committed").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.temporary);
        }
    }
}

/// Writes `bytes` to `path` atomically (see the module's text).
pub fn write(path: impl AsRef<Path>, bytes: impl AsRef<[u8]>) -> Result<()> {
    let path = path.as_ref();
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes.as_ref()).map_err(|source| write_error(path, source))?;
    file.commit()
}

fn write_error(path: &Path, source: std::io::Error) -> IoError {
    IoError::Write { path: path.display().to_string(), source }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_save_replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("salon-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("state.bin");
        write(&path, b"first").unwrap();
        write(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, vec![std::ffi::OsString::from("state.bin")]);
        // An abandoned save leaves the old file as it was.
        let mut partial = AtomicFile::create(&path).unwrap();
        partial.write_all(b"never committed").unwrap();
        let temporary = partial.temporary_path().to_path_buf();
        assert!(temporary.exists());
        drop(partial);
        assert!(!temporary.exists());
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_save_into_a_missing_folder_is_a_named_error() {
        let path = std::env::temp_dir().join("salon-no-such-folder-4b1d").join("x.bin");
        let e = write(&path, b"x").unwrap_err().to_string();
        assert!(e.contains("cannot write") && e.contains("salon-no-such-folder-4b1d"), "{e}");
    }
}
