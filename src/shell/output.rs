//! The one output layer: every file launchbench writes goes through here.
//!
//! - Checked before the work starts: not an input, not given twice, not a symbolic link (a
//!   dangling one is not followed either), not something other than a regular file, not an
//!   existing file unless replacing was asked for (`--force`), and its directory one that is
//!   (or can be made) a directory.
//! - Written whole or not at all: into a temporary file beside the target (same directory, so
//!   the same file system), synced, then renamed onto the target. A failed write (a full disk)
//!   removes the temporary file; the target is untouched.
//! - Several outputs of one command are all or none: [`Outputs`] stages each, and only when
//!   every one is whole are they renamed into place; dropped before that, it removes them.
//! - Without replacing, the rename cannot overwrite a file that appeared meanwhile: the
//!   temporary file is hard-linked to the target's name, which fails where one exists.
//!
//! A recording that streams (MCAP) keeps its own writer; it starts under a temporary name from
//! [`temp_beside`] and is put in place with [`publish`] once its session has started.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}: that is an input of this command; give the output another name")]
    Input { path: String },
    #[error("{path}: given twice as an output; give each output its own name")]
    Twice { path: String },
    #[error("{path}: a symbolic link; an output is not written through one (name the file itself)")]
    Symlink { path: String },
    #[error("{path}: not a regular file; an output is written as a file of its own")]
    NotAFile { path: String },
    #[error("{path} exists (an earlier output?); give another name, or --force to replace it")]
    Exists { path: String },
    #[error("{path}: {why}")]
    Directory { path: String, why: String },
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
}

fn shown(p: &Path) -> String {
    crate::excerpt::escape(&p.display().to_string())
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: shown(path),
        source,
    }
}

/// The directory a file goes into (`.` for a bare name).
pub fn dir_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// `path` made absolute with its directory resolved (links and `..` in it), so that two names
/// of one file compare equal; the file itself need not exist.
fn identity(path: &Path) -> PathBuf {
    let name = path.file_name().map(PathBuf::from).unwrap_or_default();
    match dir_of(path).canonicalize() {
        Ok(d) => d.join(name),
        Err(_) => std::env::current_dir().map_or_else(|_| path.to_path_buf(), |c| c.join(path)),
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => identity(a) == identity(b),
    }
}

/// Checks one output before anything runs: see the module's list. `replace`: an existing
/// regular file may be replaced.
pub fn check(path: &Path, replace: bool, inputs: &[&Path]) -> Result<(), OutputError> {
    if path.file_name().is_none() {
        return Err(OutputError::NotAFile { path: shown(path) });
    }
    if inputs.iter().any(|i| same_file(path, i)) {
        return Err(OutputError::Input { path: shown(path) });
    }
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => return Err(OutputError::Symlink { path: shown(path) }),
        Ok(m) if !m.is_file() => return Err(OutputError::NotAFile { path: shown(path) }),
        Ok(_) if !replace => return Err(OutputError::Exists { path: shown(path) }),
        Ok(_) => {}
        // Absent, or under something that is not a directory (said by `check_dir`).
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
            ) => {}
        Err(e) => return Err(io(path)(e)),
    }
    check_dir(dir_of(path))
}

/// The directory exists and takes new files, or the nearest part of it that exists is a
/// directory (it is made when the output is written).
fn check_dir(dir: &Path) -> Result<(), OutputError> {
    let mut d = dir;
    loop {
        match std::fs::metadata(d) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => {
                return Err(OutputError::Directory {
                    path: shown(d),
                    why: "not a directory, so no output can go under it".into(),
                })
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                match d.parent() {
                    Some(p) if !p.as_os_str().is_empty() => d = p,
                    _ => return Ok(()),
                }
            }
            Err(e) => return Err(io(d)(e)),
        }
    }
    if d == dir {
        // It exists: try it, so that a read-only directory is said now, not after the work.
        let (file, tmp) = create_temp(&dir.join("probe")).map_err(|e| OutputError::Directory {
            path: shown(dir),
            why: format!("cannot write there: {}", e.kind()),
        })?;
        drop(file);
        let _ = std::fs::remove_file(tmp);
    }
    Ok(())
}

/// A temporary name beside `target` (hidden, unique to this process and call).
pub fn temp_beside(target: &Path) -> PathBuf {
    static N: AtomicU64 = AtomicU64::new(0);
    let name = target
        .file_name()
        .map_or("out".into(), |n| n.to_string_lossy().into_owned());
    let n = N.fetch_add(1, Ordering::Relaxed);
    dir_of(target).join(format!(".{name}.{}-{n}.partial", std::process::id()))
}

/// Creates a new temporary file beside `target` (never an existing file, never through a link).
pub fn create_temp(target: &Path) -> std::io::Result<(File, PathBuf)> {
    let tmp = temp_beside(target);
    let f = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp)?;
    Ok((f, tmp))
}

/// Puts the whole file `tmp` in place as `target`: renamed over it when `replace`, else only
/// where no file of that name exists (then `tmp` is left where it is, for the caller).
pub fn publish(tmp: &Path, target: &Path, replace: bool) -> Result<(), OutputError> {
    if replace {
        if std::fs::symlink_metadata(target).is_ok_and(|m| !m.is_file()) {
            return Err(OutputError::NotAFile { path: shown(target) });
        }
        std::fs::rename(tmp, target).map_err(io(target))?;
    } else {
        match std::fs::hard_link(tmp, target) {
            Ok(()) => {
                let _ = std::fs::remove_file(tmp);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                return Err(OutputError::Exists { path: shown(target) })
            }
            // A file system without hard links: a check, then the rename.
            Err(_) => {
                if std::fs::symlink_metadata(target).is_ok() {
                    return Err(OutputError::Exists { path: shown(target) });
                }
                std::fs::rename(tmp, target).map_err(io(target))?;
            }
        }
    }
    // The rename itself made durable (a failure here loses nothing already written).
    if let Ok(d) = File::open(dir_of(target)) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// One command's outputs: checked together before the work, staged as they are made, put in
/// place together by [`Outputs::commit`]. Dropped uncommitted, it leaves nothing behind.
#[derive(Debug, Default)]
pub struct Outputs {
    replace: bool,
    claimed: Vec<PathBuf>,
    /// (temporary file, target), whole and synced.
    staged: Vec<(PathBuf, PathBuf)>,
}

impl Outputs {
    /// `replace`: existing files may be replaced (`--force`).
    pub fn new(replace: bool) -> Self {
        Outputs {
            replace,
            claimed: Vec::new(),
            staged: Vec::new(),
        }
    }

    /// Checks `path` as an output of this command ([`check`]), and that no other output of it
    /// is the same file.
    pub fn claim(&mut self, path: &Path, inputs: &[&Path]) -> Result<(), OutputError> {
        let id = identity(path);
        if self.claimed.contains(&id) {
            return Err(OutputError::Twice { path: shown(path) });
        }
        check(path, self.replace, inputs)?;
        self.claimed.push(id);
        Ok(())
    }

    /// Writes `bytes` for `path` (its directory made if missing) into a temporary file beside
    /// it, synced; the target is not touched until [`Outputs::commit`].
    pub fn write(&mut self, path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
        self.write_via(path, bytes, |f| Box::new(f) as Box<dyn WriteSync>)
    }

    /// [`Outputs::write`] through `sink` around the file (tests give one that fails).
    fn write_via(
        &mut self,
        path: &Path,
        bytes: &[u8],
        sink: impl FnOnce(File) -> Box<dyn WriteSync>,
    ) -> Result<(), OutputError> {
        if !self.claimed.contains(&identity(path)) {
            self.claim(path, &[])?;
        }
        let dir = dir_of(path);
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let (file, tmp) = create_temp(path).map_err(io(path))?;
        let mut w = sink(file);
        match w.write_all(bytes).and_then(|()| w.sync()) {
            Ok(()) => {
                self.staged.push((tmp, path.to_path_buf()));
                Ok(())
            }
            Err(e) => {
                drop(w);
                let _ = std::fs::remove_file(&tmp);
                Err(io(path)(e))
            }
        }
    }

    /// Writes `path` as [`Outputs::write`] does, streamed: `fill` writes into the temporary
    /// file (buffered, seekable: a format that patches its header), which is synced and staged
    /// when it returns Ok, removed when it fails. Returns what `fill` returned.
    pub fn write_streamed<T, E: From<OutputError>>(
        &mut self,
        path: &Path,
        fill: impl FnOnce(&mut std::io::BufWriter<File>) -> Result<T, E>,
    ) -> Result<T, E> {
        if !self.claimed.contains(&identity(path)) {
            self.claim(path, &[])?;
        }
        let dir = dir_of(path);
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let (file, tmp) = create_temp(path).map_err(io(path))?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        let done = fill(&mut w).and_then(|t| {
            let file = w.into_inner().map_err(|e| io(path)(e.into_error()))?;
            file.sync_all().map_err(io(path))?;
            Ok(t)
        });
        match done {
            Ok(t) => {
                self.staged.push((tmp, path.to_path_buf()));
                Ok(t)
            }
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                Err(e)
            }
        }
    }

    /// Puts every staged file in place; returns their paths. If one cannot be, those already
    /// put in place by this call are taken back (where nothing was replaced) and the rest removed.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, OutputError> {
        let staged = std::mem::take(&mut self.staged);
        let mut done: Vec<PathBuf> = Vec::new();
        for (i, (tmp, target)) in staged.iter().enumerate() {
            if let Err(e) = publish(tmp, target, self.replace) {
                if !self.replace {
                    for d in &done {
                        let _ = std::fs::remove_file(d);
                    }
                }
                for (t, _) in &staged[i..] {
                    let _ = std::fs::remove_file(t);
                }
                return Err(e);
            }
            done.push(target.clone());
        }
        Ok(done)
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        for (tmp, _) in self.staged.drain(..) {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Writes one whole output (checked as [`check`] does) in one go.
pub fn write_whole(path: &Path, bytes: &[u8], replace: bool) -> Result<PathBuf, OutputError> {
    let mut o = Outputs::new(replace);
    o.write(path, bytes)?;
    Ok(o.commit()?.remove(0))
}

/// A directory written whole or not at all (an export of many files): made under a temporary
/// name beside the target, filled, and renamed into place by [`DirOutput::commit`]. Dropped
/// uncommitted, it removes what it made.
#[derive(Debug)]
pub struct DirOutput {
    target: PathBuf,
    tmp: PathBuf,
    replace: bool,
    done: bool,
}

impl DirOutput {
    /// Checks `target` (not a symbolic link, not a file, not a directory with anything in it
    /// unless `replace`; its parent one that is or can be made a directory) and makes the
    /// temporary directory to fill. Whether an existing directory may be replaced at all is the
    /// caller's to judge first (`replace` removes what it held).
    pub fn stage(target: &Path, replace: bool) -> Result<DirOutput, OutputError> {
        if target.file_name().is_none() {
            return Err(OutputError::Directory {
                path: shown(target),
                why: "give the directory a name of its own (not `.` or `..`)".into(),
            });
        }
        match std::fs::symlink_metadata(target) {
            Ok(m) if m.file_type().is_symlink() => return Err(OutputError::Symlink { path: shown(target) }),
            Ok(m) if !m.is_dir() => {
                return Err(OutputError::Directory {
                    path: shown(target),
                    why: "not a directory; the export is a directory of its own".into(),
                })
            }
            Ok(_) if !replace && !dir_is_empty(target)? => return Err(OutputError::Exists { path: shown(target) }),
            _ => {}
        }
        let parent = dir_of(target);
        check_dir(parent)?;
        std::fs::create_dir_all(parent).map_err(io(parent))?;
        let tmp = temp_beside(target);
        std::fs::create_dir(&tmp).map_err(io(&tmp))?;
        Ok(DirOutput {
            target: target.to_path_buf(),
            tmp,
            replace,
            done: false,
        })
    }

    /// The temporary directory to write into.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Renames the filled directory into place. Without `replace` only onto nothing or an
    /// empty directory (the kernel refuses a non-empty one: a directory filled since the check
    /// is not overwritten); with it, the old directory is set aside, the new one put in place,
    /// and the old removed (put back if the new could not be).
    ///
    /// Everything in the directory is made durable first ([`sync_tree`]), so that what the
    /// rename publishes is whole after a power cut too; the parent is synced after it.
    pub fn commit(mut self) -> Result<PathBuf, OutputError> {
        sync_tree(&self.tmp)?;
        let exists = std::fs::symlink_metadata(&self.target).is_ok();
        if exists && self.replace && !dir_is_empty(&self.target)? {
            let old = temp_beside(&self.target);
            std::fs::rename(&self.target, &old).map_err(io(&self.target))?;
            if let Err(e) = std::fs::rename(&self.tmp, &self.target) {
                let _ = std::fs::rename(&old, &self.target);
                return Err(io(&self.target)(e));
            }
            let _ = std::fs::remove_dir_all(&old);
        } else {
            std::fs::rename(&self.tmp, &self.target).map_err(|e| match e.kind() {
                std::io::ErrorKind::DirectoryNotEmpty | std::io::ErrorKind::AlreadyExists => OutputError::Exists {
                    path: shown(&self.target),
                },
                _ => io(&self.target)(e),
            })?;
        }
        self.done = true;
        if let Ok(d) = File::open(dir_of(&self.target)) {
            let _ = d.sync_all();
        }
        Ok(self.target.clone())
    }
}

impl Drop for DirOutput {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Makes everything under `root` durable: every file, then every directory (their entries),
/// each fsynced, by [`SYNC_THREADS`] threads at once. A file system commits concurrent fsyncs
/// together (ext4's and XFS's journals): the Parquet export's 2 100 files of 417 days sync in
/// well under a second here, where one after another, as each file was written, took 4 s.
/// The files are opened again to sync them: Linux reports a writeback error not yet seen to a
/// later opener too (since 4.16), so none is missed.
pub fn sync_tree(root: &Path) -> Result<(), OutputError> {
    let (mut files, mut dirs) = (Vec::new(), vec![root.to_path_buf()]);
    let mut i = 0;
    while i < dirs.len() {
        let d = dirs[i].clone();
        for e in std::fs::read_dir(&d).map_err(io(&d))? {
            let e = e.map_err(io(&d))?;
            let kind = e.file_type().map_err(io(&d))?;
            if kind.is_dir() {
                dirs.push(e.path());
            } else if kind.is_file() {
                files.push(e.path());
            }
        }
        i += 1;
    }
    sync_each(&files)?;
    // The deepest first, the root last: each directory's entries once what they name is durable.
    dirs.reverse();
    sync_each(&dirs)
}

/// Threads that fsync at once in [`sync_tree`] (waiting on the disk, not on a core).
const SYNC_THREADS: usize = 16;

fn sync_each(paths: &[PathBuf]) -> Result<(), OutputError> {
    use std::sync::atomic::AtomicUsize;
    let next = AtomicUsize::new(0);
    let failed: std::sync::Mutex<Option<OutputError>> = std::sync::Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..SYNC_THREADS.min(paths.len()) {
            s.spawn(|| {
                while let Some(p) = paths.get(next.fetch_add(1, Ordering::Relaxed)) {
                    if let Err(e) = File::open(p).and_then(|f| f.sync_all()) {
                        let mut first = failed.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                        first.get_or_insert(io(p)(e));
                        // The others stop at their next file.
                        next.store(paths.len(), Ordering::Relaxed);
                        return;
                    }
                }
            });
        }
    });
    match failed.into_inner().unwrap_or_else(|poisoned| poisoned.into_inner()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn dir_is_empty(d: &Path) -> Result<bool, OutputError> {
    Ok(std::fs::read_dir(d).map_err(io(d))?.next().is_none())
}

/// A writer that can be made durable.
trait WriteSync: Write {
    fn sync(&mut self) -> std::io::Result<()>;
}

impl WriteSync for File {
    fn sync(&mut self) -> std::io::Result<()> {
        self.sync_all()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("lb-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// Takes `limit` bytes, then fails as a full disk does.
    struct Full {
        file: File,
        left: usize,
    }

    impl Write for Full {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.left == 0 {
                return Err(std::io::Error::from_raw_os_error(28) /* ENOSPC */);
            }
            let n = buf.len().min(self.left);
            self.left -= n;
            self.file.write(&buf[..n])
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl WriteSync for Full {
        fn sync(&mut self) -> std::io::Result<()> {
            self.file.sync_all()
        }
    }

    #[test]
    fn outputs_are_all_or_none_and_a_full_disk_leaves_nothing() {
        let d = scratch("full");
        let (csv, svg) = (d.join("a.csv"), d.join("a.svg"));
        let mut o = Outputs::new(false);
        o.claim(&csv, &[]).unwrap();
        o.claim(&svg, &[]).unwrap();
        o.write(&csv, b"model,t_s\n").unwrap();
        let e = o
            .write_via(&svg, &[b'x'; 10_000], |file| Box::new(Full { file, left: 4096 }))
            .unwrap_err();
        assert!(e.to_string().contains("a.svg"), "{e}");
        drop(o);
        assert!(entries(&d).is_empty(), "{:?}", entries(&d));
        // Both whole: both there, nothing else.
        let mut o = Outputs::new(false);
        o.write(&csv, b"1").unwrap();
        o.write(&svg, b"2").unwrap();
        assert!(
            entries(&d).iter().all(|n| n.ends_with(".partial")),
            "not in place before commit"
        );
        assert_eq!(o.commit().unwrap(), [csv.clone(), svg.clone()]);
        assert_eq!(entries(&d), ["a.csv", "a.svg"]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_same_path_twice_links_and_existing_files_are_refused() {
        let d = scratch("refuse");
        let out = d.join("x.csv");
        let mut o = Outputs::new(true);
        o.claim(&out, &[]).unwrap();
        let again = d.join(".").join("x.csv");
        assert!(matches!(o.claim(&again, &[]), Err(OutputError::Twice { .. })));
        // A dangling link is not followed, with or without replacing.
        let link = d.join("dangling.csv");
        std::os::unix::fs::symlink(d.join("nowhere.csv"), &link).unwrap();
        assert!(matches!(check(&link, true, &[]), Err(OutputError::Symlink { .. })));
        assert!(!d.join("nowhere.csv").exists());
        // An existing file: only when replacing; and a file that appears after the check is
        // not overwritten by the rename.
        std::fs::write(&out, b"earlier").unwrap();
        assert!(matches!(check(&out, false, &[]), Err(OutputError::Exists { .. })));
        let (f, tmp) = create_temp(&out).unwrap();
        drop(f);
        assert!(matches!(publish(&tmp, &out, false), Err(OutputError::Exists { .. })));
        assert_eq!(std::fs::read(&out).unwrap(), b"earlier");
        publish(&tmp, &out, true).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), b"");
        // An input is never an output; a file where a directory must be is said before.
        assert!(matches!(check(&out, true, &[&out]), Err(OutputError::Input { .. })));
        assert!(matches!(
            check(&out.join("report.json"), true, &[]),
            Err(OutputError::Directory { .. })
        ));
        assert!(matches!(check(&d, true, &[]), Err(OutputError::NotAFile { .. })));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_directory_output_is_whole_or_absent_and_not_renamed_onto_one_filled_meanwhile() {
        let d = scratch("dir");
        let target = d.join("lake");
        // Dropped before commit: nothing left.
        let o = DirOutput::stage(&target, false).unwrap();
        std::fs::write(o.path().join("a"), b"1").unwrap();
        drop(o);
        assert!(entries(&d).is_empty(), "{:?}", entries(&d));
        // A directory that fills while the output is made is not replaced without `replace`.
        std::fs::create_dir(&target).unwrap();
        let o = DirOutput::stage(&target, false).unwrap();
        std::fs::write(o.path().join("a"), b"new").unwrap();
        std::fs::write(target.join("b"), b"theirs").unwrap();
        assert!(matches!(o.commit(), Err(OutputError::Exists { .. })));
        assert_eq!(entries(&target), ["b"]);
        assert_eq!(entries(&d), ["lake"]);
        assert!(matches!(
            DirOutput::stage(&target, false),
            Err(OutputError::Exists { .. })
        ));
        // With `replace`: the new contents only.
        let o = DirOutput::stage(&target, true).unwrap();
        std::fs::write(o.path().join("a"), b"new").unwrap();
        assert_eq!(o.commit().unwrap(), target);
        assert_eq!(entries(&target), ["a"]);
        assert_eq!(entries(&d), ["lake"]);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
