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
use std::path::Path;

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
}
