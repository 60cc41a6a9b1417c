//! Output files that are either the old file or the whole new one.
//!
//! [`write_atomic`] writes into a temporary file in the destination's
//! folder, flushes it to disk (`fsync`), renames it over the destination and
//! flushes the folder, so a crash or a full disk never leaves a
//! half-written blob, CSV, DBC or trace behind. A failed write removes its
//! temporary file and leaves the destination as it was. [`check_writable`]
//! makes the same temporary file and removes it, so a command that computes
//! for minutes before it writes can refuse a destination it could not
//! write before it starts.

use std::fmt;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Which step of [`write_atomic`] failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// The destination has no file name (`/`, `..`, empty).
    Name,
    /// Creating the temporary file in the destination's folder.
    Create,
    /// Writing the bytes or flushing them to disk.
    Write,
    /// Renaming the temporary file over the destination.
    Rename,
    /// Flushing the folder's entry for the new file.
    SyncFolder,
}

/// A failed [`write_atomic`] or [`check_writable`]: the destination, the
/// step and the cause. Its message includes the cause's, so the cause is
/// the public [`OutputError::source`] field and not the
/// [`std::error::Error::source`] chain, which would print it twice.
#[derive(Debug)]
pub struct OutputError {
    /// The destination path.
    pub path: PathBuf,
    /// The step that failed.
    pub step: Step,
    /// The operating system's error.
    pub source: io::Error,
}

impl fmt::Display for OutputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.step {
            Step::Name => "not a file name",
            Step::Create => "cannot create a temporary file beside it",
            Step::Write => "cannot write",
            Step::Rename => "cannot rename into place",
            Step::SyncFolder => "cannot flush its folder",
        };
        write!(f, "{}: {what}: {}", self.path.display(), self.source)
    }
}

impl std::error::Error for OutputError {}

impl OutputError {
    /// `step` on the way to `path` failed with `source`.
    fn at(path: &Path, step: Step, source: io::Error) -> Self {
        Self {
            path: path.to_path_buf(),
            step,
            source,
        }
    }
}

/// The temporary file beside `path` that [`write_atomic`] writes, and the
/// folder it is in.
fn temporary_beside(path: &Path) -> Result<(tempfile::NamedTempFile, &Path), OutputError> {
    let fail = |step, source| OutputError::at(path, step, source);
    let Some(name) = path.file_name() else {
        return Err(fail(Step::Name, io::ErrorKind::InvalidInput.into()));
    };
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(name);
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    // The mode `std::fs::write` gives a new file (0666 less the umask),
    // not the temporary file's private 0600.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let tmp = builder
        .tempfile_in(folder)
        .map_err(|e| fail(Step::Create, e))?;
    Ok((tmp, folder))
}

/// Checks that [`write_atomic`] can start on `path`: it has a file name and
/// a temporary file can be made in its folder (made and removed again). The
/// destination itself is not touched.
pub fn check_writable(path: &Path) -> Result<(), OutputError> {
    temporary_beside(path).map(drop)
}

/// Writes `bytes` to `path`: all of them or, on any error, nothing (the
/// destination keeps its old contents and no temporary file is left).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let fail = |step, source| OutputError::at(path, step, source);
    let (mut tmp, folder) = temporary_beside(path)?;
    tmp.write_all(bytes)
        .and_then(|()| tmp.as_file().sync_all())
        .map_err(|e| fail(Step::Write, e))?;
    tmp.persist(path).map_err(|e| fail(Step::Rename, e.error))?;
    sync_folder(folder).map_err(|e| fail(Step::SyncFolder, e))
}

/// Flushes a folder's entries to disk, so a rename into it survives a crash.
#[cfg(unix)]
fn sync_folder(folder: &Path) -> io::Result<()> {
    std::fs::File::open(folder)?.sync_all()
}

/// Folders cannot be opened as files here; the rename is what there is.
#[cfg(not(unix))]
fn sync_folder(_folder: &Path) -> io::Result<()> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ncds-output-{name}-{}", std::process::id()));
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

    #[test]
    fn writes_new_and_replaces_old_files_leaving_no_temporary_file() {
        let d = scratch_dir("replace");
        let p = d.join("model.ncds");
        write_atomic(&p, b"first").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"first");
        write_atomic(&p, b"second, longer").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second, longer");
        assert_eq!(entries(&d), ["model.ncds"]);
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_names_the_path_and_step() {
        let d = scratch_dir("fail");
        let p = d.join("out.csv");
        write_atomic(&p, b"kept").unwrap();
        // A destination that is a non-empty folder cannot be renamed over.
        let dir_target = d.join("folder");
        std::fs::create_dir_all(dir_target.join("inside")).unwrap();
        let e = write_atomic(&dir_target, b"x").unwrap_err();
        assert_eq!(e.step, Step::Rename);
        assert!(e.to_string().starts_with(&dir_target.display().to_string()));
        // A folder that does not exist: nothing is created.
        let e = write_atomic(&d.join("missing/out.csv"), b"x").unwrap_err();
        assert_eq!(e.step, Step::Create);
        assert_eq!(std::fs::read(&p).unwrap(), b"kept");
        assert_eq!(entries(&d), ["folder", "out.csv"]);
        let e = write_atomic(Path::new("/"), b"x").unwrap_err();
        assert_eq!(e.step, Step::Name);
    }

    #[test]
    fn check_writable_refuses_what_write_atomic_would_and_leaves_nothing() {
        let d = scratch_dir("check");
        let p = d.join("model.ncds");
        check_writable(&p).unwrap();
        assert!(entries(&d).is_empty(), "{:?}", entries(&d));
        write_atomic(&p, b"old").unwrap();
        check_writable(&p).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(entries(&d), ["model.ncds"]);
        let e = check_writable(&d.join("missing/model.ncds")).unwrap_err();
        assert_eq!(e.step, Step::Create);
        assert_eq!(check_writable(Path::new("/")).unwrap_err().step, Step::Name);
    }

    #[test]
    fn the_cause_is_printed_once_by_a_reporter_that_walks_the_chain() {
        let d = scratch_dir("chain");
        let e = write_atomic(&d.join("missing/out.csv"), b"x").unwrap_err();
        // What `{:#}` of anyhow prints: the message, then each source's.
        let mut report = e.to_string();
        let mut next = std::error::Error::source(&e);
        while let Some(s) = next {
            report = format!("{report}: {s}");
            next = s.source();
        }
        let cause = e.source.to_string();
        assert_eq!(report.matches(&cause).count(), 1, "{report}");
        assert!(report.starts_with(&d.join("missing/out.csv").display().to_string()));
    }

    #[cfg(unix)]
    #[test]
    fn the_file_gets_the_mode_of_a_plain_write() {
        use std::os::unix::fs::PermissionsExt;
        let d = scratch_dir("mode");
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        std::fs::write(d.join("plain"), b"x").unwrap();
        write_atomic(&d.join("atomic"), b"x").unwrap();
        assert_eq!(mode(&d.join("atomic")), mode(&d.join("plain")));
    }

    /// Size of each version the killed writer writes.
    const VERSION_LEN: usize = 4 << 20;

    /// The writer child: replaces `path` with versions 1, 2, … (each
    /// [`VERSION_LEN`] bytes of its number) until it is killed.
    fn writer_loop(path: &Path) -> ! {
        for n in 1u8.. {
            write_atomic(path, &vec![n.max(1); VERSION_LEN]).unwrap();
        }
        unreachable!()
    }

    #[test]
    fn a_writer_killed_at_any_moment_leaves_a_whole_version() {
        if let Some(path) = std::env::var_os("NCDS_OUTPUT_KILLED_WRITER") {
            writer_loop(Path::new(&path));
        }
        let d = scratch_dir("killed");
        let p = d.join("out.bin");
        write_atomic(&p, &vec![0u8; VERSION_LEN]).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        for round in 0..16u64 {
            let mut child = std::process::Command::new(std::env::current_exe().unwrap())
                .args([
                    "--exact",
                    "tests::a_writer_killed_at_any_moment_leaves_a_whole_version",
                ])
                .env("NCDS_OUTPUT_KILLED_WRITER", &p)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20 + 13 * round));
            child.kill().unwrap();
            child.wait().unwrap();
            let got = std::fs::read(&p).unwrap();
            assert_eq!(got.len(), VERSION_LEN, "round {round}: torn length");
            assert!(
                got.iter().all(|&b| b == got[0]),
                "round {round}: mixed versions"
            );
            seen.insert(got[0]);
        }
        // The kills landed at different points of the writes.
        assert!(seen.len() > 1, "versions seen: {seen:?}");
    }

    #[test]
    fn a_bare_file_name_writes_into_the_working_folder() {
        let d = scratch_dir("bare");
        let prev = std::env::current_dir().unwrap();
        std::env::set_current_dir(&d).unwrap();
        let r = write_atomic(Path::new("bare.txt"), b"here");
        std::env::set_current_dir(prev).unwrap();
        r.unwrap();
        assert_eq!(std::fs::read(d.join("bare.txt")).unwrap(), b"here");
    }
}
