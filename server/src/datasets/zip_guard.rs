//! Reading an uploaded zip as hostile input: bounded in entries, in bytes per entry and in
//! total, in compression ratio (a zip bomb inflates a few KB into GBs), with no path that
//! could leave the dataset. What a header claims is checked first and what inflates is
//! counted as it comes, since a header can lie.

use std::io::{Cursor, Read};

/// Bounds on an uploaded zip's contents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZipLimits {
    pub max_entries: usize,
    pub max_entry_bytes: u64,
    pub max_total_bytes: u64,
    /// Uncompressed : compressed, per entry, checked once an entry passes `ratio_floor_bytes`
    /// (CSV of real recordings deflates ~3–6:1; a bomb reaches 1000:1).
    pub max_ratio: u64,
    pub ratio_floor_bytes: u64,
}

impl Default for ZipLimits {
    fn default() -> Self {
        Self {
            max_entries: 20_000,
            max_entry_bytes: 256 << 20,
            max_total_bytes: 2 << 30,
            max_ratio: 100,
            ratio_floor_bytes: 1 << 20,
        }
    }
}

/// Why an upload's zip was refused; `entry()` names the entry at fault.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ZipRefusal {
    #[error("the upload is not a zip archive: {0}")]
    NotZip(String),
    #[error("the zip has {found} entries, the limit is {limit}")]
    TooManyEntries { found: usize, limit: usize },
    #[error("{entry}: paths must be relative and may not contain `..`")]
    BadPath { entry: String },
    #[error("{entry}: is encrypted or uses a compression method other than stored or deflate")]
    Unsupported { entry: String },
    #[error("{entry}: inflates past the limit of {limit} bytes per file")]
    EntryTooLarge { entry: String, limit: u64 },
    #[error("{entry}: the archive inflates past the limit of {limit} bytes in all")]
    TotalTooLarge { entry: String, limit: u64 },
    #[error("{entry}: compression ratio over {limit}:1 (a zip bomb?)")]
    Ratio { entry: String, limit: u64 },
    #[error("{entry}: is corrupt: {reason}")]
    Corrupt { entry: String, reason: String },
}

impl ZipRefusal {
    /// The entry at fault, when one is.
    pub fn entry(&self) -> Option<&str> {
        match self {
            ZipRefusal::NotZip(_) | ZipRefusal::TooManyEntries { .. } => None,
            ZipRefusal::BadPath { entry }
            | ZipRefusal::Unsupported { entry }
            | ZipRefusal::EntryTooLarge { entry, .. }
            | ZipRefusal::TotalTooLarge { entry, .. }
            | ZipRefusal::Ratio { entry, .. }
            | ZipRefusal::Corrupt { entry, .. } => Some(entry),
        }
    }
}

/// Whether a zip entry's name is a plain relative path inside the archive.
fn safe_path(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('/')
        && !name.starts_with('\\')
        && !name.contains('\0')
        // A drive letter or an alternate data stream.
        && !name.contains(':')
        && name.split(['/', '\\']).all(|c| c != "..")
}

/// The files of `bytes` (a zip) as `(path, contents)`, directories skipped, within `limits`.
pub fn read_zip(bytes: &[u8], limits: &ZipLimits) -> Result<Vec<(String, Vec<u8>)>, ZipRefusal> {
    let mut archive =
        zip::ZipArchive::new(Cursor::new(bytes)).map_err(|e| ZipRefusal::NotZip(e.to_string()))?;
    if archive.len() > limits.max_entries {
        return Err(ZipRefusal::TooManyEntries {
            found: archive.len(),
            limit: limits.max_entries,
        });
    }
    let mut out = Vec::new();
    let mut total = 0u64;
    for i in 0..archive.len() {
        // The raw name, before the crate's own sanitising, is what is judged.
        let name = match archive.name_for_index(i) {
            Some(n) => n.to_string(),
            None => return Err(ZipRefusal::NotZip(format!("entry {i} has no name"))),
        };
        if !safe_path(&name) {
            return Err(ZipRefusal::BadPath { entry: name });
        }
        let mut file = match archive.by_index(i) {
            Ok(f) => f,
            Err(zip::result::ZipError::UnsupportedArchive(_)) => {
                return Err(ZipRefusal::Unsupported { entry: name });
            }
            Err(e) => {
                return Err(ZipRefusal::Corrupt {
                    entry: name,
                    reason: e.to_string(),
                });
            }
        };
        if file.is_dir() {
            continue;
        }
        if file.encrypted() {
            return Err(ZipRefusal::Unsupported { entry: name });
        }
        let remaining = limits.max_total_bytes.saturating_sub(total);
        if file.size() > limits.max_entry_bytes {
            return Err(ZipRefusal::EntryTooLarge {
                entry: name,
                limit: limits.max_entry_bytes,
            });
        }
        if file.size() > remaining {
            return Err(ZipRefusal::TotalTooLarge {
                entry: name,
                limit: limits.max_total_bytes,
            });
        }
        let compressed = file.compressed_size().max(1);
        // Read at most one byte past what may be taken, whatever the header said.
        let cap = limits.max_entry_bytes.min(remaining);
        let mut buf = Vec::with_capacity(file.size().min(cap) as usize);
        if let Err(e) = (&mut file).take(cap + 1).read_to_end(&mut buf) {
            return Err(ZipRefusal::Corrupt {
                entry: name,
                reason: e.to_string(),
            });
        }
        let len = buf.len() as u64;
        if len > cap {
            return Err(if cap == limits.max_entry_bytes {
                ZipRefusal::EntryTooLarge {
                    entry: name,
                    limit: limits.max_entry_bytes,
                }
            } else {
                ZipRefusal::TotalTooLarge {
                    entry: name,
                    limit: limits.max_total_bytes,
                }
            });
        }
        if len > limits.ratio_floor_bytes && len / compressed > limits.max_ratio {
            return Err(ZipRefusal::Ratio {
                entry: name,
                limit: limits.max_ratio,
            });
        }
        total += len;
        out.push((name, buf));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use zip::write::SimpleFileOptions;

    fn zip_of(files: &[(&str, &[u8])]) -> Vec<u8> {
        let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
        for (name, bytes) in files {
            w.start_file(*name, SimpleFileOptions::default()).unwrap();
            w.write_all(bytes).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn check(files: &[(&str, &[u8])], limits: ZipLimits, expected: Result<usize, &str>) {
        let got = read_zip(&zip_of(files), &limits);
        match (got, expected) {
            (Ok(v), Ok(n)) => assert_eq!(v.len(), n),
            (Err(e), Err(entry)) => assert_eq!(e.entry(), Some(entry), "{e}"),
            (got, expected) => panic!("got {got:?}, expected {expected:?}"),
        }
    }

    #[test]
    fn plain_files_are_read_and_hostile_ones_refused_by_name() {
        let ok = ZipLimits::default();
        check(&[("a/b.csv", b"x"), ("a/c.toml", b"y")], ok, Ok(2));
        check(
            &[("a/../../etc/passwd", b"x")],
            ok,
            Err("a/../../etc/passwd"),
        );
        check(&[("/etc/passwd", b"x")], ok, Err("/etc/passwd"));
        check(&[("C:/x", b"x")], ok, Err("C:/x"));
        let zeros = vec![0u8; 4 << 20];
        check(&[("bomb.csv", &zeros)], ok, Err("bomb.csv"));
        let tight = ZipLimits {
            max_entry_bytes: 10,
            ..ok
        };
        check(&[("big.csv", b"0123456789a")], tight, Err("big.csv"));
        let total = ZipLimits {
            max_total_bytes: 15,
            ..ok
        };
        check(
            &[("a", b"0123456789"), ("b", b"0123456789")],
            total,
            Err("b"),
        );
    }

    #[test]
    fn what_is_not_a_zip_is_refused() {
        assert!(matches!(
            read_zip(b"subject,trial\n1,2\n", &ZipLimits::default()),
            Err(ZipRefusal::NotZip(_))
        ));
        let entries = ZipLimits {
            max_entries: 1,
            ..ZipLimits::default()
        };
        assert!(matches!(
            read_zip(&zip_of(&[("a", b""), ("b", b"")]), &entries),
            Err(ZipRefusal::TooManyEntries { found: 2, .. })
        ));
    }
}
