//! Opening the files of a run directory as untrusted input (issue 24, item 9): a run
//! directory may be writable by others or tampered with between the roles, so its files are
//! opened without following a final symlink (`O_NOFOLLOW`: a `log-9.csv -> /dev/zero` is
//! refused instead of read without end, and a repair never truncates a link's target), only
//! if they are regular files, and read within a bound (the size at open, and a cap per kind of
//! file). Outside the real-time path: these are the supervisor's and the report's reads.

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// Largest summary, report or config file read [bytes] (ours are a few kB).
pub const MAX_SMALL_FILE: u64 = 4 << 20;

/// Why a run-directory file was not opened or read.
#[derive(Debug, thiserror::Error)]
pub enum SafeFileError {
    /// open(2) or read(2) failed (a symlink is refused with ELOOP).
    #[error("cannot open {path}: {source}{hint}")]
    Open {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
        /// What ELOOP means here.
        hint: &'static str,
    },
    /// Not a regular file (a FIFO, a device, a directory).
    #[error("{path} is not a regular file ({kind}); refusing to read it")]
    NotRegular {
        /// The file.
        path: String,
        /// What it is.
        kind: &'static str,
    },
    /// Larger than the bound for its kind.
    #[error("{path} is {size} bytes, more than the {max} bytes such a file may have; refusing to read it")]
    TooLarge {
        /// The file.
        path: String,
        /// Its size.
        size: u64,
        /// The bound.
        max: u64,
    },
}

impl From<SafeFileError> for std::io::Error {
    fn from(e: SafeFileError) -> Self {
        let kind = match &e {
            SafeFileError::Open { source, .. } => source.kind(),
            _ => std::io::ErrorKind::InvalidData,
        };
        std::io::Error::new(kind, e.to_string())
    }
}

fn kind_of(ft: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "a directory"
    } else if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Open `path` for reading (and writing when `write`) without following a final symlink and
/// only if it is a regular file; returns it with its size at open.
pub fn open_regular(path: &Path, write: bool) -> Result<(File, u64), SafeFileError> {
    let p = || path.display().to_string();
    let f = OpenOptions::new()
        .read(true)
        .write(write)
        // O_NONBLOCK: opening a FIFO must not block before the type check below.
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC)
        .open(path)
        .map_err(|source| SafeFileError::Open {
            path: p(),
            hint: if source.raw_os_error() == Some(libc::ELOOP) {
                " (it is a symbolic link: run-directory files are not followed through links)"
            } else {
                ""
            },
            source,
        })?;
    let md = f.metadata().map_err(|source| SafeFileError::Open {
        path: p(),
        source,
        hint: "",
    })?;
    if !md.file_type().is_file() {
        return Err(SafeFileError::NotRegular {
            path: p(),
            kind: kind_of(md.file_type()),
        });
    }
    Ok((f, md.len()))
}

/// A reader of the regular file `path`, ending at its size at open (a file that grows while
/// read is read to that size only).
pub fn open_bounded(path: &Path) -> Result<std::io::Take<File>, SafeFileError> {
    let (f, len) = open_regular(path, false)?;
    Ok(f.take(len))
}

/// The whole regular file `path` if it has at most `max` bytes.
pub fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, SafeFileError> {
    let (f, len) = open_regular(path, false)?;
    if len > max {
        return Err(SafeFileError::TooLarge {
            path: path.display().to_string(),
            size: len,
            max,
        });
    }
    let mut buf = Vec::with_capacity(len as usize);
    f.take(len.min(max))
        .read_to_end(&mut buf)
        .map_err(|source| SafeFileError::Open {
            path: path.display().to_string(),
            source,
            hint: "",
        })?;
    Ok(buf)
}

/// [`read_bounded`] as UTF-8 text.
pub fn read_text_bounded(path: &Path, max: u64) -> Result<String, SafeFileError> {
    let b = read_bounded(path, max)?;
    String::from_utf8(b).map_err(|e| SafeFileError::Open {
        path: path.display().to_string(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        hint: "",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_devices_and_large_files_are_refused() {
        let dir = std::env::temp_dir().join(format!("fuzzyloop-safe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("ok.txt");
        std::fs::write(&ok, "abc").unwrap();
        assert_eq!(read_text_bounded(&ok, 10).unwrap(), "abc");
        assert!(matches!(
            read_bounded(&ok, 2),
            Err(SafeFileError::TooLarge { size: 3, .. })
        ));
        let link = dir.join("zero.csv");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        let e = read_bounded(&link, 10).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        let e = read_bounded(Path::new("/dev/zero"), 10).unwrap_err();
        assert!(matches!(e, SafeFileError::NotRegular { .. }), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
