//! An output directory that never lies: one process at a time, new files written under
//! temporary names, and a commit that removes the old manifest before any old output is
//! replaced, so a directory whose `manifest.json` says `"complete": true` holds exactly
//! that run.
//!
//! - **Lock**: `.bgn.lock` in the directory, held with an advisory file lock for the life
//!   of the process (the system drops it when the process dies, even by `kill -9`, so it is
//!   never stale). It records who holds it; a second process is refused with that text.
//! - **Temporary files** are named `.NAME.tmp-PID`; those of this process are removed if it
//!   fails before committing (on drop), those a killed process left behind are removed when
//!   the next process takes the lock.
//! - **Commit**: removes `manifest.json`, renames every temporary file to its name, removes
//!   the outputs this run does not write (an older run's), and writes the manifest last.

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::run::tables::{MANIFEST, OutputError, io_err};

/// The lock file of an output directory.
pub const LOCK: &str = ".bgn.lock";

/// An output directory held by this process.
#[derive(Debug)]
pub struct OutDir {
    path: PathBuf,
    /// Held for the life of the value (the lock goes with the file handle).
    lock: File,
    /// Temporary files of this process not yet committed: (temporary path, final name).
    pending: Vec<(PathBuf, String)>,
}

impl OutDir {
    /// Creates `path` if needed and takes its lock; `what` (e.g. `bgn run my.toml`) is
    /// recorded for a second process to name. Refused, naming the holder, while another
    /// process holds it; an error here (an unwritable directory) comes before any
    /// computation.
    pub fn lock(path: &Path, what: &str) -> Result<OutDir, OutputError> {
        if path.exists() && !path.is_dir() {
            return Err(OutputError::Format {
                path: path.to_path_buf(),
                reason: "exists and is not a directory: choose another output directory".into(),
            });
        }
        fs::create_dir_all(path).map_err(io_err(path))?;
        let lock_path = path.join(LOCK);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(io_err(&lock_path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                return Err(OutputError::Locked {
                    path: path.to_path_buf(),
                    holder: if holder.is_empty() {
                        "another bgn process".into()
                    } else {
                        holder.to_string()
                    },
                });
            }
            Err(fs::TryLockError::Error(e)) => return Err(io_err(&lock_path)(e)),
        }
        let host = std::env::var("HOSTNAME")
            .ok()
            .or_else(|| fs::read_to_string("/etc/hostname").ok())
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty())
            .unwrap_or_else(|| "this host".into());
        let since = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let text = format!(
            "`{what}` (pid {} on {host}, since unix time {since})\n",
            std::process::id()
        );
        file.set_len(0).map_err(io_err(&lock_path))?;
        file.rewind().map_err(io_err(&lock_path))?;
        file.write_all(text.as_bytes())
            .map_err(io_err(&lock_path))?;
        let dir = OutDir {
            path: path.to_path_buf(),
            lock: file,
            pending: Vec::new(),
        };
        dir.remove_stale_temporaries()?;
        Ok(dir)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Removes the temporary files that a killed process left behind (we hold the lock, so
    /// no other process is writing them).
    fn remove_stale_temporaries(&self) -> Result<(), OutputError> {
        let mut dirs = vec![self.path.clone()];
        while let Some(d) = dirs.pop() {
            let Ok(entries) = fs::read_dir(&d) else {
                continue;
            };
            for e in entries.flatten() {
                let p = e.path();
                let name = e.file_name().to_string_lossy().into_owned();
                if p.is_dir() && !name.starts_with('.') {
                    dirs.push(p);
                } else if name.starts_with('.') && name.contains(".tmp-") {
                    fs::remove_file(&p).map_err(io_err(&p))?;
                }
            }
        }
        Ok(())
    }

    /// A new temporary file for the output `name` (a path relative to the directory, such
    /// as `plots/area.svg`), registered for the commit.
    pub fn temporary(&mut self, name: &str) -> Result<PathBuf, OutputError> {
        let path = self.path.join(name);
        let parent = path.parent().unwrap_or(&self.path).to_path_buf();
        fs::create_dir_all(&parent).map_err(io_err(&parent))?;
        let file_name = path
            .file_name()
            .map_or_else(|| name.to_string(), |f| f.to_string_lossy().into_owned());
        let tmp = parent.join(format!(".{file_name}.tmp-{}", std::process::id()));
        self.pending.push((tmp.clone(), name.to_string()));
        Ok(tmp)
    }

    /// Writes a whole small file (a plot) to a temporary name for the commit.
    pub fn write(&mut self, name: &str, bytes: &[u8]) -> Result<(), OutputError> {
        let tmp = self.temporary(name)?;
        fs::write(&tmp, bytes).map_err(io_err(&tmp))
    }

    /// Makes the new outputs the directory's: removes the old manifest first, renames every
    /// temporary file into place, removes `stale` outputs (names relative to the directory:
    /// files or directories of an older run that this one does not write), then writes the
    /// manifest text. Returns the files committed.
    pub fn commit(&mut self, stale: &[&str], manifest: &str) -> Result<Vec<PathBuf>, OutputError> {
        let mpath = self.path.join(MANIFEST);
        if mpath.exists() {
            fs::remove_file(&mpath).map_err(io_err(&mpath))?;
        }
        let mut files = Vec::new();
        for (tmp, name) in std::mem::take(&mut self.pending) {
            let path = self.path.join(&name);
            fs::rename(&tmp, &path).map_err(io_err(&path))?;
            files.push(path);
        }
        for name in stale {
            let p = self.path.join(name);
            if files.contains(&p) {
                continue;
            }
            if p.is_dir() {
                fs::remove_dir_all(&p).map_err(io_err(&p))?;
            } else if p.exists() {
                fs::remove_file(&p).map_err(io_err(&p))?;
            }
        }
        let tmp = self
            .path
            .join(format!(".{MANIFEST}.tmp-{}", std::process::id()));
        let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(manifest.as_bytes()).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        fs::rename(&tmp, &mpath).map_err(io_err(&mpath))?;
        files.push(mpath);
        Ok(files)
    }
}

impl Drop for OutDir {
    /// A run that fails before its commit leaves no temporary file behind. The lock is
    /// released explicitly: a child process forked meanwhile (by another thread) shares the
    /// open lock file until it execs, and closing our handle alone would leave the lock
    /// held by that copy for a moment.
    fn drop(&mut self) {
        for (tmp, _) in &self.pending {
            let _ = fs::remove_file(tmp);
        }
        let _ = self.lock.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_by_name_and_temporaries_are_cleaned() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let mut a = OutDir::lock(&out, "bgn run first.toml").unwrap();
        let e = OutDir::lock(&out, "bgn run second.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bgn run first.toml") && e.contains("pid"), "{e}");
        let t = a.temporary("summary.csv").unwrap();
        fs::write(&t, "x").unwrap();
        drop(a);
        assert!(!t.exists(), "a failed run leaves no temporary file");
        // A killed process's temporaries are removed by the next holder.
        let stale = out.join(".timeseries.csv.tmp-1");
        fs::write(&stale, "x").unwrap();
        let mut b = OutDir::lock(&out, "bgn run second.toml").unwrap();
        assert!(!stale.exists());
        fs::write(out.join("old.csv"), "old").unwrap();
        fs::write(out.join(MANIFEST), "{}").unwrap();
        let t = b.temporary("summary.csv").unwrap();
        fs::write(&t, "new").unwrap();
        let files = b.commit(&["old.csv"], "{\"complete\": true}\n").unwrap();
        assert_eq!(files.len(), 2);
        assert_eq!(fs::read_to_string(out.join("summary.csv")).unwrap(), "new");
        assert!(!out.join("old.csv").exists());
        assert!(!t.exists());
    }
}
