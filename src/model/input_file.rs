//! Reading an input file (a sweep, a polygon) as untrusted data.
//!
//! An input file may be anything a path can name: a device (`/dev/zero`), a FIFO that never
//! ends, a directory, a link to any of these, a file of gigabytes, or text in an encoding
//! the program does not expect. [`read_text`] turns each of these into an error that names
//! the path and what is wrong, before any parser sees the text:
//!
//! - the path, links followed, must be a regular file;
//! - its size must be at most the [`Limit`] of its kind of file, checked on the metadata
//!   and again while reading (a file that grows, or a `/proc` file that reports size 0,
//!   is read through `take(limit + 1)` and rejected once it passes the limit);
//! - the text is UTF-8, with or without a byte order mark (which is dropped), or UTF-16
//!   little or big endian *with* a byte order mark (decoded); anything else, and any NUL
//!   byte (binary data, or UTF-16 without a byte order mark), is an error naming the line
//!   (1-based) and the byte offset of the first bad byte.
//!
//! This module never parses the text and uses only `std` and `thiserror`.

use std::io::Read;
use std::path::Path;

use thiserror::Error;

/// The largest sweep file read: a sweep is a few hundred lines of TOML; 16 MiB leaves room
/// for long generated lists of parameters and still refuses a runaway file at once.
pub const MAX_SWEEP_BYTES: u64 = 16 << 20;

/// The largest polygon file read: a curve has at most 2^20 nodes (the sweep's limit on
/// `nodes`, [`crate::model::polygon_file::MAX_NODES_PER_CURVE`]) and a line `x,y` with two
/// full-precision numbers, a sign and an exponent each, is up to about 60 bytes, so
/// 2^20 * 64 bytes = 64 MiB.
pub const MAX_POLYGON_BYTES: u64 = 64 << 20;

/// The size limit of one kind of input file, and its name for the messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limit {
    /// At most this many bytes.
    pub bytes: u64,
    /// What the file is, as a message says it: "sweep file".
    pub what: &'static str,
}

/// A sweep file: at most [`MAX_SWEEP_BYTES`].
pub const SWEEP_FILE: Limit = Limit {
    bytes: MAX_SWEEP_BYTES,
    what: "sweep file",
};

/// A polygon (CSV) file: at most [`MAX_POLYGON_BYTES`].
pub const POLYGON_FILE: Limit = Limit {
    bytes: MAX_POLYGON_BYTES,
    what: "polygon file",
};

/// Why an input file was not read. Each message starts with (or names) the path.
#[derive(Debug, Error)]
pub enum InputFileError {
    #[error("cannot read {what} {path}: {source}")]
    Io {
        path: String,
        what: &'static str,
        source: std::io::Error,
    },
    #[error("{path}: is {kind}, not a regular file (a {what} must be a regular file)")]
    NotRegular {
        path: String,
        what: &'static str,
        kind: &'static str,
    },
    #[error("{path}: {size} bytes, over the limit of {} for a {what}", bytes_text(*limit))]
    TooLarge {
        path: String,
        what: &'static str,
        size: u64,
        limit: u64,
    },
    #[error(
        "{path}: grew past the limit of {} for a {what} while it was read \
         ({size} bytes when opened)",
        bytes_text(*limit)
    )]
    Grew {
        path: String,
        what: &'static str,
        size: u64,
        limit: u64,
    },
    #[error(
        "{path}: line {line}: not UTF-8 (first bad byte at offset {offset} of the file); \
         save it as UTF-8, or as UTF-16 with a byte order mark"
    )]
    NotUtf8 {
        path: String,
        line: u64,
        offset: u64,
    },
    #[error(
        "{path}: line {line}: a NUL byte (offset {offset} of the file): not a text file, or \
         UTF-16 without a byte order mark"
    )]
    Nul {
        path: String,
        line: u64,
        offset: u64,
    },
    #[error("{path}: UTF-16 {endian} (byte order mark) with an odd number of bytes ({size})")]
    OddUtf16 {
        path: String,
        endian: &'static str,
        size: u64,
    },
    #[error("{path}: line {line}: an unpaired UTF-16 surrogate (UTF-16 {endian})")]
    BadUtf16 {
        path: String,
        endian: &'static str,
        line: u64,
    },
}

/// `67108864 bytes (64 MiB)`, or `100 bytes` below 1 KiB.
fn bytes_text(bytes: u64) -> String {
    const KIB: u64 = 1 << 10;
    const MIB: u64 = 1 << 20;
    if bytes >= MIB && bytes.is_multiple_of(MIB) {
        format!("{bytes} bytes ({} MiB)", bytes / MIB)
    } else if bytes >= KIB && bytes.is_multiple_of(KIB) {
        format!("{bytes} bytes ({} KiB)", bytes / KIB)
    } else {
        format!("{bytes} bytes")
    }
}

/// Reads the text of the input file at `path` (links followed): a regular file of at most
/// `limit.bytes` bytes, in UTF-8 (a byte order mark is dropped) or UTF-16 LE or BE with a
/// byte order mark (decoded to UTF-8). See the module doc for every rule.
///
/// A FIFO is rejected from its metadata, before it is opened (opening it would wait for a
/// writer); a path swapped for a FIFO between that check and the open can still block.
pub fn read_text(path: &Path, limit: Limit) -> Result<String, InputFileError> {
    let shown = path.display().to_string();
    let io = |source| InputFileError::Io {
        path: shown.clone(),
        what: limit.what,
        source,
    };
    let regular = |meta: &std::fs::Metadata| -> Result<(), InputFileError> {
        match kind_of(&meta.file_type()) {
            None => Ok(()),
            Some(kind) => Err(InputFileError::NotRegular {
                path: shown.clone(),
                what: limit.what,
                kind,
            }),
        }
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    regular(&meta)?;
    let file = std::fs::File::open(path).map_err(io)?;
    // The metadata of what was opened: the path may have been swapped since.
    let meta = file.metadata().map_err(io)?;
    regular(&meta)?;
    let size = meta.len();
    if size > limit.bytes {
        return Err(InputFileError::TooLarge {
            path: shown,
            what: limit.what,
            size,
            limit: limit.bytes,
        });
    }
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    file.take(limit.bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > limit.bytes {
        return Err(InputFileError::Grew {
            path: shown,
            what: limit.what,
            size,
            limit: limit.bytes,
        });
    }
    decode(bytes).map_err(|bad| bad.at(shown))
}

/// What a path is when it is not a regular file (`None` when it is).
fn kind_of(t: &std::fs::FileType) -> Option<&'static str> {
    if t.is_file() {
        return None;
    }
    if t.is_dir() {
        return Some("a directory");
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return Some("a character device");
        }
        if t.is_block_device() {
            return Some("a block device");
        }
        if t.is_fifo() {
            return Some("a FIFO (named pipe)");
        }
        if t.is_socket() {
            return Some("a socket");
        }
    }
    Some("neither a file nor a directory")
}

/// A decoding error before the path is known.
#[derive(Debug, PartialEq)]
enum BadText {
    NotUtf8 { line: u64, offset: u64 },
    Nul { line: u64, offset: u64 },
    OddUtf16 { endian: &'static str, size: u64 },
    BadUtf16 { endian: &'static str, line: u64 },
}

impl BadText {
    fn at(self, path: String) -> InputFileError {
        match self {
            BadText::NotUtf8 { line, offset } => InputFileError::NotUtf8 { path, line, offset },
            BadText::Nul { line, offset } => InputFileError::Nul { path, line, offset },
            BadText::OddUtf16 { endian, size } => InputFileError::OddUtf16 { path, endian, size },
            BadText::BadUtf16 { endian, line } => InputFileError::BadUtf16 { path, endian, line },
        }
    }
}

const UTF8_BOM: &[u8] = &[0xEF, 0xBB, 0xBF];
const UTF16LE_BOM: &[u8] = &[0xFF, 0xFE];
const UTF16BE_BOM: &[u8] = &[0xFE, 0xFF];

/// The text of a file's bytes: UTF-8 (byte order mark dropped) or UTF-16 with a byte order
/// mark; no NUL anywhere. Offsets count the file's bytes, byte order mark included.
fn decode(bytes: Vec<u8>) -> Result<String, BadText> {
    let text = if let Some(rest) = bytes.strip_prefix(UTF8_BOM) {
        utf8(rest, UTF8_BOM.len())?
    } else if let Some(rest) = bytes.strip_prefix(UTF16LE_BOM) {
        utf16(rest, "LE", u16::from_le_bytes)?
    } else if let Some(rest) = bytes.strip_prefix(UTF16BE_BOM) {
        utf16(rest, "BE", u16::from_be_bytes)?
    } else {
        match String::from_utf8(bytes) {
            Ok(text) => text,
            Err(e) => {
                let at = e.utf8_error().valid_up_to();
                return Err(BadText::NotUtf8 {
                    line: line_at(e.as_bytes(), at),
                    offset: at as u64,
                });
            }
        }
    };
    // A NUL is valid UTF-8 but never text; it is what ASCII saved as UTF-16 without a byte
    // order mark looks like, which would otherwise reach the parser as garbled lines.
    if let Some(at) = text.bytes().position(|b| b == 0) {
        return Err(BadText::Nul {
            line: line_at(text.as_bytes(), at),
            offset: at as u64,
        });
    }
    Ok(text)
}

fn utf8(bytes: &[u8], skipped: usize) -> Result<String, BadText> {
    match std::str::from_utf8(bytes) {
        Ok(text) => Ok(text.to_owned()),
        Err(e) => {
            let at = e.valid_up_to();
            Err(BadText::NotUtf8 {
                line: line_at(bytes, at),
                offset: (skipped + at) as u64,
            })
        }
    }
}

fn utf16(bytes: &[u8], endian: &'static str, unit: fn([u8; 2]) -> u16) -> Result<String, BadText> {
    if !bytes.len().is_multiple_of(2) {
        return Err(BadText::OddUtf16 {
            endian,
            size: bytes.len() as u64 + 2,
        });
    }
    let units = bytes.chunks_exact(2).map(|c| unit([c[0], c[1]]));
    let mut text = String::with_capacity(bytes.len() / 2);
    let mut line = 1;
    for c in char::decode_utf16(units) {
        match c {
            Ok(c) => {
                line += u64::from(c == '\n');
                text.push(c);
            }
            Err(_) => return Err(BadText::BadUtf16 { endian, line }),
        }
    }
    Ok(text)
}

/// The 1-based line of byte `at`: one more than the newlines before it.
fn line_at(bytes: &[u8], at: usize) -> u64 {
    1 + bytes[..at.min(bytes.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: Limit = Limit {
        bytes: 16,
        what: "test file",
    };

    fn file_with(bytes: &[u8]) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("in.txt");
        std::fs::write(&path, bytes).unwrap();
        (dir, path)
    }

    fn utf16_bytes(text: &str, bom: [u8; 2], bytes: fn(u16) -> [u8; 2]) -> Vec<u8> {
        let mut out = bom.to_vec();
        out.extend(text.encode_utf16().flat_map(bytes));
        out
    }

    #[test]
    fn utf8_with_and_without_bom() {
        assert_eq!(decode(b"a,b\r\n".to_vec()).unwrap(), "a,b\r\n");
        assert_eq!(decode(b"\xEF\xBB\xBFa,b\r\n".to_vec()).unwrap(), "a,b\r\n");
        assert_eq!(decode("é\n".as_bytes().to_vec()).unwrap(), "é\n");
    }

    #[test]
    fn utf16_with_bom_is_decoded() {
        let text = "x,y\r\n0,0\r\né,1\n";
        let le = utf16_bytes(text, [0xFF, 0xFE], u16::to_le_bytes);
        let be = utf16_bytes(text, [0xFE, 0xFF], u16::to_be_bytes);
        assert_eq!(decode(le.clone()).unwrap(), text);
        assert_eq!(decode(be).unwrap(), text);
        // An odd byte count and an unpaired surrogate (on line 2) are errors.
        let mut odd = le.clone();
        odd.push(b'0');
        assert!(matches!(
            decode(odd),
            Err(BadText::OddUtf16 { endian: "LE", .. })
        ));
        let mut lone = utf16_bytes("0\n", [0xFF, 0xFE], u16::to_le_bytes);
        lone.extend(0xD800u16.to_le_bytes());
        assert_eq!(
            decode(lone),
            Err(BadText::BadUtf16 {
                endian: "LE",
                line: 2
            })
        );
    }

    #[test]
    fn invalid_utf8_names_line_and_offset() {
        let (_d, path) = file_with(b"0,0\n1,0\n0,\xFF1\n");
        let e = read_text(&path, POLYGON_FILE).unwrap_err();
        assert!(
            matches!(
                e,
                InputFileError::NotUtf8 {
                    line: 3,
                    offset: 10,
                    ..
                }
            ),
            "{e:?}"
        );
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("{}: line 3: not UTF-8", path.display())),
            "{msg}"
        );
        // Offsets count the byte order mark.
        assert_eq!(
            decode(b"\xEF\xBB\xBF0\n\xC3".to_vec()),
            Err(BadText::NotUtf8 { line: 2, offset: 5 })
        );
    }

    #[test]
    fn nul_bytes_and_utf16_without_bom_are_rejected() {
        let no_bom: Vec<u8> = "0,0\n1,0\n"
            .encode_utf16()
            .flat_map(u16::to_le_bytes)
            .collect();
        assert_eq!(decode(no_bom), Err(BadText::Nul { line: 1, offset: 1 }));
        assert_eq!(
            decode(b"0,0\n1\x00\n".to_vec()),
            Err(BadText::Nul { line: 2, offset: 5 })
        );
    }

    #[test]
    fn size_limit() {
        let (_d, path) = file_with(&[b'1'; 16]);
        assert_eq!(read_text(&path, SMALL).unwrap().len(), 16);
        let (_d, path) = file_with(&[b'1'; 17]);
        let e = read_text(&path, SMALL).unwrap_err();
        assert!(
            matches!(
                e,
                InputFileError::TooLarge {
                    size: 17,
                    limit: 16,
                    ..
                }
            ),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            format!(
                "{}: 17 bytes, over the limit of 16 bytes for a test file",
                path.display()
            )
        );
        let big = InputFileError::TooLarge {
            path: "path/to/x.csv".into(),
            what: POLYGON_FILE.what,
            size: 70_000_000,
            limit: MAX_POLYGON_BYTES,
        };
        assert_eq!(
            big.to_string(),
            "path/to/x.csv: 70000000 bytes, over the limit of 67108864 bytes (64 MiB) for a \
             polygon file"
        );
        assert_eq!(bytes_text(MAX_SWEEP_BYTES), "16777216 bytes (16 MiB)");
        assert_eq!(bytes_text(2048), "2048 bytes (2 KiB)");
    }

    #[test]
    fn missing_file_and_directory() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.csv");
        let e = read_text(&missing, POLYGON_FILE).unwrap_err();
        assert!(matches!(e, InputFileError::Io { .. }), "{e:?}");
        assert!(
            e.to_string()
                .starts_with(&format!("cannot read polygon file {}: ", missing.display())),
            "{e}"
        );
        let e = read_text(dir.path(), SWEEP_FILE).unwrap_err();
        assert!(
            matches!(
                e,
                InputFileError::NotRegular {
                    kind: "a directory",
                    ..
                }
            ),
            "{e:?}"
        );
    }

    /// `/dev/zero` and a link to it never end: rejected from the metadata, not by reading.
    #[cfg(unix)]
    #[test]
    fn devices_and_links_to_them_are_rejected() {
        let zero = Path::new("/dev/zero");
        if !zero.exists() {
            return;
        }
        let started = std::time::Instant::now();
        let e = read_text(zero, POLYGON_FILE).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/dev/zero: is a character device, not a regular file (a polygon file must be a \
             regular file)"
        );
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("zero.csv");
        std::os::unix::fs::symlink(zero, &link).unwrap();
        let e = read_text(&link, POLYGON_FILE).unwrap_err();
        assert!(
            matches!(
                e,
                InputFileError::NotRegular {
                    kind: "a character device",
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(started.elapsed() < std::time::Duration::from_secs(1));
        // A link to a regular file is followed.
        let target = dir.path().join("real.csv");
        std::fs::write(&target, "0,0\n").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        assert_eq!(read_text(&link, POLYGON_FILE).unwrap(), "0,0\n");
    }

    /// A FIFO is rejected before it is opened (opening it would wait for a writer).
    #[cfg(unix)]
    #[test]
    fn fifo_is_rejected_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe.csv");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if !made.is_ok_and(|s| s.success()) {
            return; // no mkfifo here: nothing to test
        }
        let e = read_text(&fifo, POLYGON_FILE).unwrap_err();
        assert!(
            matches!(
                e,
                InputFileError::NotRegular {
                    kind: "a FIFO (named pipe)",
                    ..
                }
            ),
            "{e:?}"
        );
    }

    /// A regular file that reports size 0 but has content (as `/proc` files do) is still
    /// read through the limit.
    #[cfg(target_os = "linux")]
    #[test]
    fn proc_files_are_read_through_the_limit() {
        let status = Path::new("/proc/self/status");
        if !status.exists() {
            return;
        }
        let e = read_text(status, SMALL).unwrap_err();
        assert!(
            matches!(
                e,
                InputFileError::Grew {
                    size: 0,
                    limit: 16,
                    ..
                }
            ),
            "{e:?}"
        );
    }
}
