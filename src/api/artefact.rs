//! Reading a job's served artefacts without following links.
//!
//! A run directory is written by the service, but anything that can write
//! into it (another local user of a shared data directory, a compromised
//! engine) could plant `history.csv -> /etc/passwd`; a plain `read` would
//! serve the target. Here every component under the run directory is
//! checked to be what it claims (a real directory, then a regular file)
//! and the file is opened with `O_NOFOLLOW`, so a link in the last
//! component fails at the open itself, not only at the check.

use std::io::{self, Read as _};
use std::path::{Path, PathBuf};

use crate::store::{RunFile, RunFiles};

/// In the message of every refusal: what
/// [`super::engine::EngineError::io`] tells a refused file by ("exists,
/// but is not served": a 404 for the client, not a 500).
pub const NOT_SERVED: &str = "not served";

/// The contents of `run_dir/<rel[0]>/…/<rel[n]>`: every `rel` component but
/// the last a real directory, the last a regular file, none a symlink, none
/// `..` or empty. Refused: `io::ErrorKind::InvalidInput`, naming the path.
pub fn read(run_dir: &Path, rel: &[&str]) -> io::Result<Vec<u8>> {
    let refuse = |why: &str, p: &Path| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{}: {why}; {NOT_SERVED}", p.display()),
        )
    };
    let Some((last, dirs)) = rel.split_last() else {
        return Err(refuse("no file named", run_dir));
    };
    let mut path = run_dir.to_path_buf();
    if !std::fs::symlink_metadata(&path)?.is_dir() {
        return Err(refuse("the run directory is not a directory", &path));
    }
    for part in rel {
        if part.is_empty() || *part == "." || *part == ".." || part.contains(['/', '\\']) {
            return Err(refuse("not a plain name", &path.join(part)));
        }
    }
    for dir in dirs {
        path.push(dir);
        if !std::fs::symlink_metadata(&path)?.is_dir() {
            return Err(refuse("not a directory (a link?)", &path));
        }
    }
    path.push(last);
    let mut file = open_no_follow(&path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(refuse("not a regular file", &path));
    }
    let mut bytes = Vec::with_capacity(meta.len().min(64 << 20) as usize);
    file.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// [`read`] as UTF-8 text.
pub fn read_to_string(run_dir: &Path, rel: &[&str]) -> io::Result<String> {
    String::from_utf8(read(run_dir, rel)?)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

/// The marker of a run directory that is a whole copy of what attempt N
/// left (its content is N): written last, after every file is in place.
/// Not itself a run file.
pub const COPY_MARKER: &str = ".attempt";

/// Every regular file under `run_dir` (links and other kinds skipped, as
/// [`read`] refuses them), by name, names relative with `/` between parts;
/// without the [`COPY_MARKER`].
pub fn collect(run_dir: &Path) -> io::Result<Vec<RunFile>> {
    fn walk(root: &Path, rel: &mut Vec<String>, out: &mut Vec<RunFile>) -> io::Result<()> {
        let dir = rel.iter().fold(root.to_path_buf(), |p, part| p.join(part));
        for entry in std::fs::read_dir(&dir)? {
            let entry = entry?;
            let Ok(name) = entry.file_name().into_string() else {
                continue;
            };
            let kind = entry.file_type()?;
            rel.push(name);
            if kind.is_dir() {
                walk(root, rel, out)?;
            } else if kind.is_file() && !(rel.len() == 1 && rel[0] == COPY_MARKER) {
                let parts: Vec<&str> = rel.iter().map(String::as_str).collect();
                let body = read(root, &parts)?;
                out.push(RunFile {
                    name: rel.join("/"),
                    body,
                });
            }
            rel.pop();
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(run_dir, &mut Vec::new(), &mut out)?;
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

/// Marks `run_dir` as a whole copy of what `attempt` left.
pub fn mark_copy(run_dir: &Path, attempt: u32) -> io::Result<()> {
    std::fs::write(run_dir.join(COPY_MARKER), attempt.to_string())
}

/// Whether `run_dir` is marked as a whole copy of `attempt`.
pub fn is_copy_of(run_dir: &Path, attempt: u32) -> bool {
    read_to_string(run_dir, &[COPY_MARKER]).is_ok_and(|s| s.trim() == attempt.to_string())
}

/// `run_dir`, made a whole copy of `stored` unless it is one already: the
/// files are written into a fresh directory beside it, marked, and then
/// put in its place, so a reader sees the old copy or the new one, never
/// half of one. A stored name that is not a plain relative path (it never
/// is: the store only holds what [`collect`] found) is refused.
pub fn current_copy(run_dir: &Path, stored: &RunFiles) -> io::Result<()> {
    if is_copy_of(run_dir, stored.attempt) {
        return Ok(());
    }
    let parent = run_dir.parent().ok_or_else(|| {
        io::Error::new(io::ErrorKind::InvalidInput, "a run directory has a parent")
    })?;
    crate::store::private_dir(parent)?;
    let name = run_dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("run");
    // Unique to this call: two requests may bring the same job at once.
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let fresh = parent.join(format!(".{name}.new.{}.{n}", std::process::id()));
    let stale = parent.join(format!(".{name}.stale.{}.{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&fresh);
    crate::store::private_dir(&fresh)?;
    let written = write_copy(&fresh, stored);
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&fresh);
        return Err(e);
    }
    // A stale copy moves aside first (a directory cannot be renamed over a
    // non-empty one), then goes.
    let moved = match std::fs::rename(run_dir, &stale) {
        Ok(()) => true,
        Err(e) if e.kind() == io::ErrorKind::NotFound => false,
        Err(e) => return Err(e),
    };
    if let Err(e) = std::fs::rename(&fresh, run_dir) {
        let _ = std::fs::remove_dir_all(&fresh);
        // Another request put its copy in place first: that one serves.
        if !is_copy_of(run_dir, stored.attempt) {
            return Err(e);
        }
    }
    if moved {
        std::fs::remove_dir_all(&stale)?;
    }
    Ok(())
}

/// Writes `stored`'s files into the empty directory `dir`, and the marker.
fn write_copy(dir: &Path, stored: &RunFiles) -> io::Result<()> {
    for file in &stored.files {
        let parts: Vec<&str> = file.name.split('/').collect();
        if parts
            .iter()
            .any(|p| p.is_empty() || *p == "." || *p == ".." || p.contains('\\'))
            || file.name == COPY_MARKER
        {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!(
                    "the store holds a run file named {:?}, not a plain path",
                    file.name
                ),
            ));
        }
        let path: PathBuf = parts.iter().fold(dir.to_path_buf(), |p, part| p.join(part));
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::write(&path, &file.body)?;
    }
    mark_copy(dir, stored.attempt)
}

#[cfg(unix)]
fn open_no_follow(path: &Path) -> io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt as _;
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| {
            // ELOOP is how O_NOFOLLOW says "a link".
            if e.raw_os_error() == Some(libc::ELOOP) {
                io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("{}: a symbolic link; {NOT_SERVED}", path.display()),
                )
            } else {
                e
            }
        })
}

#[cfg(not(unix))]
fn open_no_follow(path: &Path) -> io::Result<std::fs::File> {
    if std::fs::symlink_metadata(path)?.file_type().is_symlink() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{}: a symbolic link; {NOT_SERVED}", path.display()),
        ));
    }
    std::fs::File::open(path)
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    #[test]
    fn regular_files_inside_only() {
        let root = tempfile::tempdir().unwrap();
        let outside = root.path().join("secret");
        std::fs::write(&outside, "root:x:0:0").unwrap();
        let run = root.path().join("run");
        std::fs::create_dir_all(run.join("plots/gusty")).unwrap();
        std::fs::write(run.join("history.csv"), "i,cost\n").unwrap();
        std::fs::write(run.join("plots/gusty/attitude.png"), "png").unwrap();
        assert_eq!(read(&run, &["history.csv"]).unwrap(), b"i,cost\n");
        assert_eq!(
            read(&run, &["plots", "gusty", "attitude.png"]).unwrap(),
            b"png"
        );

        symlink(&outside, run.join("best.json")).unwrap();
        let e = read(&run, &["best.json"]).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{e}");
        assert!(e.to_string().contains("symbolic link"), "{e}");

        std::fs::create_dir_all(root.path().join("elsewhere")).unwrap();
        std::fs::write(root.path().join("elsewhere/attitude.png"), "theirs").unwrap();
        symlink(root.path().join("elsewhere"), run.join("plots/mass")).unwrap();
        let e = read(&run, &["plots", "mass", "attitude.png"]).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{e}");

        std::fs::create_dir(run.join("result.json")).unwrap();
        assert!(read(&run, &["result.json"]).is_err());
        let fifo = run.join("fifo.png");
        assert!(
            std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .unwrap()
                .success()
        );
        let e = read(&run, &["fifo.png"]).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        for bad in ["..", "", "a/b", "."] {
            assert!(read(&run, &[bad]).is_err(), "{bad}");
        }
    }

    fn stored(attempt: u32, files: &[(&str, &[u8])]) -> RunFiles {
        RunFiles {
            attempt,
            files: files
                .iter()
                .map(|(name, body)| RunFile {
                    name: name.to_string(),
                    body: body.to_vec(),
                })
                .collect(),
        }
    }

    #[test]
    fn collect_takes_regular_files_only_and_a_copy_gives_them_back() {
        let root = tempfile::tempdir().unwrap();
        std::fs::write(root.path().join("secret"), "root:x:0:0").unwrap();
        let run = root.path().join("jobs/j1");
        std::fs::create_dir_all(run.join("plots/gusty")).unwrap();
        std::fs::write(run.join("history.csv"), "i,cost\n").unwrap();
        std::fs::write(run.join("plots/gusty/attitude.png"), [0u8, 255, 1]).unwrap();
        symlink(root.path().join("secret"), run.join("best.json")).unwrap();
        symlink(root.path(), run.join("plots/mass")).unwrap();
        mark_copy(&run, 3).unwrap();
        let files = collect(&run).unwrap();
        let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["history.csv", "plots/gusty/attitude.png"]);
        assert_eq!(files[1].body, [0, 255, 1]);

        // Another node: no directory yet; then a stale copy of attempt 1.
        let there = root.path().join("other/jobs/j1");
        let want = RunFiles { attempt: 2, files };
        current_copy(&there, &want).unwrap();
        assert!(is_copy_of(&there, 2) && !is_copy_of(&there, 1));
        assert_eq!(collect(&there).unwrap(), want.files);
        let stale = root.path().join("stale/jobs/j1");
        current_copy(
            &stale,
            &stored(1, &[("old.csv", b"x"), ("history.csv", b"old")]),
        )
        .unwrap();
        std::fs::write(stale.join("convergence.png"), "drawn from attempt 1").unwrap();
        current_copy(&stale, &want).unwrap();
        assert_eq!(
            collect(&stale).unwrap(),
            want.files,
            "nothing of attempt 1 is left"
        );
        let leftovers: Vec<_> = std::fs::read_dir(stale.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers, ["j1"], "no temporary directory is left behind");
        // A current copy is left alone: what was drawn into it stays.
        std::fs::write(stale.join("convergence.png"), "drawn").unwrap();
        current_copy(&stale, &want).unwrap();
        assert!(stale.join("convergence.png").exists());
    }

    #[test]
    fn a_stored_name_that_leaves_the_directory_is_refused() {
        let root = tempfile::tempdir().unwrap();
        let run = root.path().join("jobs/j1");
        for bad in [
            "../escape",
            "/etc/passwd",
            "a//b",
            "plots/./x",
            COPY_MARKER,
            "a\\b",
        ] {
            let e = current_copy(&run, &stored(1, &[("ok", b"1"), (bad, b"2")])).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidData, "{bad}: {e}");
            assert!(!run.exists(), "{bad}: a refused copy leaves nothing");
        }
        assert!(!root.path().join("escape").exists());
    }
}
