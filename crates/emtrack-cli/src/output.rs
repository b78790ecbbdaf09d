//! Writing a command's output file (`calibrate … --output FILE`): `-` is standard output;
//! a regular file (or a new path) is replaced atomically; anything else is written in
//! place.
//!
//! Why not always atomically: a rename replaces the directory entry, so writing
//! `--output /dev/null` (as root), a named pipe or a terminal that way would put a
//! regular file where the device or the pipe was. Such outputs are opened and written
//! as they are. A symbolic link is followed: its target is written (atomically if the
//! target is a regular file or does not exist yet), and the link itself stays.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// Whether `path` means standard output.
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// The name of an output in messages: `stdout` for `-`, else the path.
pub fn display_name(path: &Path) -> String {
    if is_stdout(path) {
        "stdout".into()
    } else {
        path.display().to_string()
    }
}

/// Most symbolic links followed before giving up (as the kernel's ELOOP limit).
const MAX_LINKS: usize = 40;

/// The path a write to `path` lands on: `path` with its chain of symbolic links
/// followed, also to a target that does not exist yet (a dangling link is a request to
/// create its target).
fn resolve_links(path: &Path) -> anyhow::Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&p)
                    .with_context(|| format!("cannot read the link {}", p.display()))?;
                p = match p.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            _ => return Ok(p),
        }
    }
    bail!(
        "{}: more than {MAX_LINKS} symbolic links (a loop?)",
        path.display()
    )
}

/// Writes `text` to `path` (see the module documentation for what each kind of path
/// gets). A write error names the path; a closed standard output stays a broken-pipe
/// I/O error in the chain (not a failure for the caller's `main`).
pub fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    if is_stdout(path) {
        let mut out = std::io::stdout().lock();
        out.write_all(text.as_bytes())?;
        out.flush()?;
        return Ok(());
    }
    let target = resolve_links(path)?;
    let name = path.display();
    match std::fs::metadata(&target) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            write_atomic(&target, text, None).with_context(|| format!("cannot write {name}"))
        }
        Err(e) => Err(e).with_context(|| format!("cannot write {name}")),
        Ok(m) if m.is_file() => write_atomic(&target, text, Some(m.permissions()))
            .with_context(|| format!("cannot write {name}")),
        Ok(m) if m.is_dir() => bail!("{name}: is a directory, expected a file"),
        Ok(_) => {
            // A device, a named pipe, a socket: write into it, never replace it.
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .open(&target)
                .with_context(|| format!("cannot open {name}"))?;
            f.write_all(text.as_bytes())
                .and_then(|()| f.flush())
                .with_context(|| format!("cannot write {name}"))
        }
    }
}

/// `text` into a temporary file beside `path`, then renamed over it: a reader never
/// sees half a file, and a failed write leaves the old file as it was. The new file
/// keeps the old one's permissions.
fn write_atomic(
    path: &Path,
    text: &str,
    permissions: Option<std::fs::Permissions>,
) -> std::io::Result<()> {
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        if let Some(p) = permissions {
            f.set_permissions(p)?;
        }
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("emtrack-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn new_and_regular_files_are_replaced() {
        let d = dir("regular");
        let p = d.join("cal.toml");
        write_text(&p, "one\n").unwrap();
        write_text(&p, "two\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two\n");
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            1,
            "no temporary left"
        );
    }

    #[cfg(unix)]
    #[test]
    fn symlinks_are_followed_and_kept() {
        let d = dir("link");
        let target = d.join("real.toml");
        std::fs::write(&target, "old\n").unwrap();
        let link = d.join("link.toml");
        std::os::unix::fs::symlink("real.toml", &link).unwrap();
        write_text(&link, "new\n").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new\n");
        // A dangling link creates its target.
        let dangling = d.join("dangling.toml");
        std::os::unix::fs::symlink("created.toml", &dangling).unwrap();
        write_text(&dangling, "made\n").unwrap();
        assert!(
            std::fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(
            std::fs::read_to_string(d.join("created.toml")).unwrap(),
            "made\n"
        );
    }

    #[test]
    fn a_directory_is_refused() {
        let d = dir("dir");
        let e = write_text(&d, "x").unwrap_err().to_string();
        assert!(e.contains("is a directory, expected a file"), "{e}");
    }
}
