//! Atomic output: write to a temporary sibling, then rename over the target, so a reader
//! never sees a half-written file and a crash leaves the old file (or none) in place.
//! Outputs never destroy what they did not write: a file is written only over a regular
//! file (never over a device, a pipe or a directory), and a directory only over an empty
//! one unless [`Overwrite::Replace`] is asked for, which swaps the finished directory in
//! and removes the old one only once the new one is in place. Temporary siblings are
//! named `.<target>.tmp-<pid>-<n>` ([`stale_temps`] finds those a killed run left).

use crate::error::{Error, Result};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary sibling path of `target` (same directory, so the rename is atomic).
pub fn temp_sibling(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    target.with_file_name(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// What a directory output does when its target already holds something.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Overwrite {
    /// Refuse a target that is not an empty directory (the default).
    #[default]
    Refuse,
    /// Replace an existing directory: the new one is renamed into place first, then the
    /// old one is removed (a crash in between leaves the old one beside it, nothing lost).
    Replace,
}

/// The temporary sibling to write a file output at `target` in, once `target` is known
/// to be absent or a regular file (see [`write_file`]).
pub fn file_temp(target: &Path) -> Result<PathBuf> {
    check_file_target(target)?;
    Ok(temp_sibling(target))
}

/// Refuses a file output at `target` that exists and is not a regular file.
fn check_file_target(target: &Path) -> Result<()> {
    match std::fs::metadata(target) {
        Ok(m) if !m.is_file() => Err(Error::InvalidArgument(format!(
            "{}: exists and is not a regular file; refusing to write over it",
            target.display()
        ))),
        _ => Ok(()),
    }
}

/// Refuses a directory output at `target` that exists and is not a directory, or is a
/// non-empty directory unless `overwrite` is [`Overwrite::Replace`].
fn check_dir_target(target: &Path, overwrite: Overwrite) -> Result<()> {
    let Ok(m) = std::fs::symlink_metadata(target) else {
        return Ok(());
    };
    if !m.is_dir() {
        return Err(Error::InvalidArgument(format!(
            "{}: exists and is not a directory; refusing to replace it",
            target.display()
        )));
    }
    let empty = std::fs::read_dir(target)
        .map_err(|e| Error::io(target, e))?
        .next()
        .is_none();
    if empty || overwrite == Overwrite::Replace {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "{}: the output directory is not empty; refusing to replace it (ask to replace it, e.g. `--force`)",
            target.display()
        )))
    }
}

/// Temporary siblings (`.<name>.tmp-<pid>-<n>`) in `dir` whose writing process is no
/// longer running: what a killed run left behind. Processes are looked up in `/proc`;
/// where there is none, every temporary sibling is listed.
pub fn stale_temps(dir: &Path) -> Result<Vec<PathBuf>> {
    let proc = Path::new("/proc");
    let mut stale = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name
            .strip_prefix('.')
            .and_then(|n| n.rsplit_once(".tmp-"))
            .and_then(|(_, rest)| rest.split_once('-'))
            .and_then(|(pid, n)| n.parse::<u64>().ok().and(pid.parse::<u32>().ok()))
        else {
            continue;
        };
        if !proc.is_dir() || !proc.join(pid.to_string()).exists() {
            stale.push(e.path());
        }
    }
    stale.sort();
    Ok(stale)
}

/// Writes `target` atomically with the bytes produced by `fill`; refuses a target that
/// exists and is not a regular file.
pub fn write_file<F>(target: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    check_file_target(target)?;
    let tmp = temp_sibling(target);
    let result = (|| {
        let f = File::create(&tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, f);
        fill(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, target)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(target, e));
    }
    Ok(())
}

/// A file written as a stream into a temporary sibling and renamed into place by
/// [`AtomicFile::commit`], for outputs that grow while a long run goes on. Dropped
/// without commit, the temporary file is removed.
#[derive(Debug)]
pub struct AtomicFile {
    target: PathBuf,
    tmp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `target`; refuses a target that exists and is not a regular file.
    pub fn create(target: &Path) -> Result<Self> {
        let tmp = file_temp(target)?;
        let f = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(AtomicFile {
            target: target.to_path_buf(),
            tmp,
            writer: Some(BufWriter::with_capacity(1 << 16, f)),
        })
    }

    /// Flushes, syncs and renames the file into place.
    pub fn commit(mut self) -> Result<()> {
        let result = (|| {
            let w = self
                .writer
                .take()
                .ok_or_else(|| std::io::Error::other("closed"))?;
            let f = w.into_inner().map_err(|e| e.into_error())?;
            f.sync_all()?;
            std::fs::rename(&self.tmp, &self.target)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result.map_err(|e| Error::io(&self.target, e))
    }
}

impl std::io::Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.writer {
            Some(w) => w.write(buf),
            None => Err(std::io::Error::other("closed")),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.writer {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// A directory written in a temporary sibling and renamed into place by [`AtomicDir::commit`].
/// Dropped without commit, the temporary directory is removed.
#[derive(Debug)]
pub struct AtomicDir {
    target: PathBuf,
    tmp: PathBuf,
    overwrite: Overwrite,
    committed: bool,
}

impl AtomicDir {
    /// Starts writing `target`; refuses it up front (before any work) if it exists and is
    /// not a directory, or is a non-empty one that `overwrite` does not replace.
    pub fn create(target: &Path, overwrite: Overwrite) -> Result<Self> {
        check_dir_target(target, overwrite)?;
        let tmp = temp_sibling(target);
        std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(AtomicDir {
            target: target.to_path_buf(),
            tmp,
            overwrite,
            committed: false,
        })
    }
    /// Where to write the directory's contents now.
    pub fn path(&self) -> &Path {
        &self.tmp
    }
    /// Puts the finished directory at `target`: renamed onto an absent or empty target;
    /// with [`Overwrite::Replace`], the old directory is first renamed aside and removed
    /// once the new one is in place. Checked again here, so a target filled meanwhile is
    /// refused too.
    pub fn commit(mut self) -> Result<()> {
        check_dir_target(&self.target, self.overwrite)?;
        let old = std::fs::symlink_metadata(&self.target)
            .is_ok()
            .then(|| temp_sibling(&self.target));
        if let Some(old) = &old {
            std::fs::rename(&self.target, old).map_err(|e| Error::io(&self.target, e))?;
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.target) {
            // Put the old directory back where it was.
            if let Some(old) = &old {
                let _ = std::fs::rename(old, &self.target);
            }
            return Err(Error::io(&self.target, e));
        }
        self.committed = true;
        if let Some(old) = old {
            std::fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
        }
        Ok(())
    }
}

impl Drop for AtomicDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("atomic-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn fill(dir: &AtomicDir, text: &str) {
        write_file(&dir.path().join("out.txt"), |w| {
            std::io::Write::write_all(w, text.as_bytes())
        })
        .unwrap();
    }

    #[test]
    fn a_streamed_file_appears_only_at_commit_and_a_dropped_one_leaves_nothing() {
        use std::io::Write;
        let root = scratch("stream");
        let target = root.join("index.csv");
        std::fs::write(&target, "old").unwrap();
        let mut f = AtomicFile::create(&target).unwrap();
        f.write_all(b"new, ").unwrap();
        f.write_all(b"grown").unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new, grown");
        let mut f = AtomicFile::create(&target).unwrap();
        f.write_all(b"abandoned").unwrap();
        drop(f);
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new, grown");
        assert!(stale_temps(&root).unwrap().is_empty());
        assert_eq!(std::fs::read_dir(&root).unwrap().count(), 1);
        assert!(
            AtomicFile::create(&root).is_err(),
            "a directory is not written over"
        );
    }

    #[test]
    fn a_directory_output_keeps_a_users_files_unless_asked_to_replace_them() {
        let root = scratch("dirs");
        let target = root.join("out");
        // Absent and empty targets are written.
        let d = AtomicDir::create(&target, Overwrite::Refuse).unwrap();
        fill(&d, "first");
        d.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(target.join("out.txt")).unwrap(),
            "first"
        );
        // A non-empty one is refused up front, and its files survive.
        std::fs::write(target.join("mine.txt"), "the user's").unwrap();
        let e = AtomicDir::create(&target, Overwrite::Refuse).unwrap_err();
        assert!(e.to_string().contains("not empty"), "{e}");
        assert!(target.join("mine.txt").exists());
        // Filled between create and commit: refused at commit, the new files dropped.
        let late = root.join("late");
        let d = AtomicDir::create(&late, Overwrite::Refuse).unwrap();
        fill(&d, "new");
        std::fs::create_dir_all(&late).unwrap();
        std::fs::write(late.join("mine.txt"), "the user's").unwrap();
        assert!(d.commit().is_err());
        assert!(late.join("mine.txt").exists());
        // Replace swaps the finished directory in and removes the old one.
        let d = AtomicDir::create(&target, Overwrite::Replace).unwrap();
        fill(&d, "second");
        d.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(target.join("out.txt")).unwrap(),
            "second"
        );
        assert!(!target.join("mine.txt").exists());
        // A file where the directory should go is never replaced.
        let file = root.join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(AtomicDir::create(&file, Overwrite::Replace).is_err());
        // Nothing temporary is left.
        let left: Vec<_> = std::fs::read_dir(&root)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_file_output_refuses_what_is_not_a_regular_file_and_stale_temps_are_found() {
        let root = scratch("files");
        let dir = root.join("a-dir");
        std::fs::create_dir_all(&dir).unwrap();
        assert!(write_file(&dir, |w| std::io::Write::write_all(w, b"x")).is_err());
        assert!(dir.is_dir());
        if Path::new("/dev/null").exists() {
            let e = write_file(Path::new("/dev/null"), |w| {
                std::io::Write::write_all(w, b"x")
            });
            assert!(e.unwrap_err().to_string().contains("not a regular file"));
        }
        let f = root.join("f.txt");
        write_file(&f, |w| std::io::Write::write_all(w, b"1")).unwrap();
        write_file(&f, |w| std::io::Write::write_all(w, b"2")).unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "2");
        // A temporary sibling of a process that no longer runs (pid 0 never names one in
        // /proc) is stale; one of this process is not.
        std::fs::write(root.join(".f.txt.tmp-0-3"), "left").unwrap();
        let mine = temp_sibling(&f);
        std::fs::write(&mine, "writing").unwrap();
        assert_eq!(
            stale_temps(&root).unwrap(),
            vec![root.join(".f.txt.tmp-0-3")]
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
