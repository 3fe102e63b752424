//! Writing output files without writing through a link: a file decswarm writes replaces
//! what was at its path, and a symbolic link there (or in the directory's place) is
//! refused, so that a run directory gathered from elsewhere (`sweep --merge`) cannot make
//! `export` or `plot` write outside it. A hard link at the path is unlinked first, so its
//! other names keep their contents.

use std::fs::File;
use std::io;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

fn refused(path: &Path, what: &str) -> io::Error {
    io::Error::other(format!("{}: {what}; decswarm writes no file through one", path.display()))
}

/// Makes `path` free for a new file: nothing there, or a regular file, which is unlinked.
/// A symbolic link or anything else (a directory, a FIFO, a device) is refused.
pub fn fresh(path: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(refused(path, "a symbolic link")),
        Ok(m) if !m.is_file() => Err(refused(path, "not a regular file")),
        Ok(_) => std::fs::remove_file(path),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// A new file at `path` (see [`fresh`]), opened for writing; never through a link, even
/// one made between the check and the open.
pub fn create(path: &Path) -> io::Result<File> {
    fresh(path)?;
    std::fs::OpenOptions::new().write(true).create_new(true).custom_flags(libc::O_NOFOLLOW).open(path)
}

/// Writes a whole file at `path`, as [`create`].
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> io::Result<()> {
    use io::Write;
    create(path)?.write_all(bytes.as_ref())
}

/// Creates the directory `dir` (and its parents) unless it is there; a symbolic link in
/// its place is refused.
pub fn dir(dir: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(dir) {
        Ok(m) if m.file_type().is_symlink() => Err(refused(dir, "a symbolic link")),
        Ok(m) if !m.is_dir() => Err(refused(dir, "not a directory")),
        Ok(_) => Ok(()),
        Err(_) => std::fs::create_dir_all(dir),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_link_is_refused_and_a_hard_link_keeps_its_contents() {
        let d = std::env::temp_dir().join(format!("decswarm-output-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let target = d.join("target");
        std::fs::write(&target, "keep").unwrap();
        std::os::unix::fs::symlink(&target, d.join("sym")).unwrap();
        let e = write(&d.join("sym"), "x").unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        std::os::unix::fs::symlink(&d, d.join("symdir")).unwrap();
        assert!(dir(&d.join("symdir")).is_err());
        std::fs::hard_link(&target, d.join("hard")).unwrap();
        write(&d.join("hard"), "new").unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep");
        assert_eq!(std::fs::read_to_string(d.join("hard")).unwrap(), "new");
        write(&d.join("plain"), "a").unwrap();
        write(&d.join("plain"), "b").unwrap();
        assert_eq!(std::fs::read_to_string(d.join("plain")).unwrap(), "b");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
