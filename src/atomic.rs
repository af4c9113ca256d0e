//! Outputs, all or nothing per command. Every output path is checked and a temporary staged beside
//! it *before* the work ([`Outputs::add`]): a bad extension, two flags naming one file, a target
//! that is not a regular file (a directory, a device, a FIFO) or a directory that cannot be
//! written is refused before anything runs. The command then fills each temporary, and
//! [`Outputs::commit`] renames them all; a failure anywhere, or dropping the set, removes every
//! temporary (and the directories it created) and leaves every target untouched.
//!
//! A symlink is written through (its target is replaced, the link kept). `-` is stdout: the bytes
//! are kept in memory and written at the commit, and the human text of the command goes to stderr.
//! Temporaries are registered with `cleanup`, which removes them on SIGINT or SIGTERM.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::cleanup;

/// A set of outputs staged for one command.
#[derive(Default)]
pub struct Outputs {
    items: Vec<Item>,
    /// Directories created for the outputs, outermost first (removed again unless committed).
    created_dirs: Vec<PathBuf>,
    committed: bool,
}

/// An output of an [`Outputs`] set.
#[derive(Clone, Copy, Debug)]
pub struct OutputId(usize);

struct Item {
    /// The flag that named it (`-o`, `--stats`), for messages.
    flag: String,
    /// The path as given.
    shown: PathBuf,
    dest: Dest,
    written: bool,
}

enum Dest {
    File {
        /// The file to replace (symlinks resolved).
        target: PathBuf,
        /// Its lexically normalised absolute form, to find two flags naming one file.
        key: PathBuf,
        tmp: Option<tempfile::NamedTempFile>,
    },
    Stdout(Vec<u8>),
}

impl Outputs {
    pub fn new() -> Outputs {
        Outputs::default()
    }

    /// Check and stage an output. `extensions` (lower case, without the dot) are the accepted
    /// ones, compared case-insensitively; empty accepts any. `-` is stdout (one output at most).
    pub fn add(&mut self, flag: &str, path: &Path, extensions: &[&str]) -> Result<OutputId> {
        let id = OutputId(self.items.len());
        if path.as_os_str() == "-" {
            if let Some(other) = self
                .items
                .iter()
                .find(|i| matches!(i.dest, Dest::Stdout(_)))
            {
                bail!(
                    "{flag} -: only one output can go to stdout, and {} - already does",
                    other.flag
                );
            }
            crate::console::text_to_stderr();
            self.items.push(Item {
                flag: flag.to_string(),
                shown: path.to_path_buf(),
                dest: Dest::Stdout(Vec::new()),
                written: false,
            });
            return Ok(id);
        }
        let at = format!("{flag} {}", path.display());
        if path.file_name().is_none() {
            bail!("{at}: not a file path");
        }
        if !extensions.is_empty()
            && extension_of(path).is_none_or(|e| !extensions.contains(&e.as_str()))
        {
            let list: Vec<String> = extensions.iter().map(|e| format!(".{e}")).collect();
            bail!(
                "{at}: expected a {} file (the extension decides the format)",
                list.join(" or ")
            );
        }
        // By type, before anything is created: texsim replaces regular files only.
        if let Ok(m) = fs::metadata(path) {
            if !m.is_file() {
                bail!(
                    "{at} is {}: texsim only replaces regular files (use `-` for stdout)",
                    crate::limits::file_kind(&m)
                );
            }
        }
        let target = resolve_symlinks(path).with_context(|| at.clone())?;
        let key = absolute_lexical(&target)?;
        if let Some(other) = self
            .items
            .iter()
            .find(|i| matches!(&i.dest, Dest::File { key: k, .. } if *k == key))
        {
            bail!(
                "{at} and {} {} name the same file",
                other.flag,
                other.shown.display()
            );
        }
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        self.create_dir(&dir).with_context(|| at.clone())?;
        // Created and registered under the registry's lock: a signal cannot fall in between.
        let mut live = cleanup::registry();
        let tmp = tempfile::Builder::new()
            .prefix(".texsim-tmp-")
            .tempfile_in(&dir)
            .with_context(|| {
                format!("{at}: cannot create a temporary file in {}", dir.display())
            })?;
        live.push(tmp.path().to_path_buf());
        drop(live);
        self.items.push(Item {
            flag: flag.to_string(),
            shown: path.to_path_buf(),
            dest: Dest::File {
                target,
                key,
                tmp: Some(tmp),
            },
            written: false,
        });
        Ok(id)
    }

    /// Whether some output goes to stdout.
    pub fn uses_stdout(&self) -> bool {
        self.items.iter().any(|i| matches!(i.dest, Dest::Stdout(_)))
    }

    /// Fill an output (once).
    pub fn write(
        &mut self,
        id: OutputId,
        write: impl FnOnce(&mut dyn Write) -> Result<()>,
    ) -> Result<()> {
        let item = &mut self.items[id.0];
        let shown = item.shown.display().to_string();
        match &mut item.dest {
            Dest::Stdout(buf) => write(buf).context("writing to stdout")?,
            Dest::File { tmp, .. } => {
                let file = tmp.as_mut().expect("staged until the commit").as_file_mut();
                let mut out = BufWriter::new(file);
                write(&mut out).with_context(|| format!("writing {shown}"))?;
                out.flush().with_context(|| format!("writing {shown}"))?;
            }
        }
        item.written = true;
        Ok(())
    }

    /// A handle on an output's staged temporary, to write it as the work goes (a stream of any
    /// length in bounded memory); the commit still renames it with the others. Not for stdout.
    pub fn stream(&mut self, id: OutputId) -> Result<fs::File> {
        let item = &mut self.items[id.0];
        let shown = item.shown.display().to_string();
        match &item.dest {
            Dest::Stdout(_) => bail!("{} -: this output cannot go to stdout", item.flag),
            Dest::File { tmp, .. } => {
                let file = tmp.as_ref().expect("staged until the commit").as_file();
                let handle = file
                    .try_clone()
                    .with_context(|| format!("writing {shown}"))?;
                item.written = true;
                Ok(handle)
            }
        }
    }

    /// Fill an output with bytes.
    pub fn write_bytes(&mut self, id: OutputId, bytes: &[u8]) -> Result<()> {
        self.write(id, |w| Ok(w.write_all(bytes)?))
    }

    /// Put every output in place: sync the temporaries, write stdout, then rename all of them
    /// while holding the cleanup registry (a signal waits for the renames).
    pub fn commit(mut self) -> Result<()> {
        for item in &self.items {
            if !item.written {
                bail!("{} {} was not written", item.flag, item.shown.display());
            }
        }
        for item in &self.items {
            if let Dest::File {
                target,
                tmp: Some(tmp),
                ..
            } = &item.dest
            {
                set_output_permissions(tmp, target);
                tmp.as_file()
                    .sync_all()
                    .with_context(|| format!("syncing {}", item.shown.display()))?;
            }
        }
        for item in &self.items {
            if let Dest::Stdout(buf) = &item.dest {
                let mut out = std::io::stdout().lock();
                out.write_all(buf)
                    .and_then(|_| out.flush())
                    .context("writing to stdout")?;
            }
        }
        let mut live = cleanup::registry();
        let mut failure = None;
        for item in &mut self.items {
            let Dest::File { target, tmp, .. } = &mut item.dest else {
                continue;
            };
            let t = tmp.take().expect("staged until the commit");
            let tmp_path = t.path().to_path_buf();
            match t.persist(&*target) {
                Ok(_) => cleanup::unregister_locked(&mut live, &tmp_path),
                Err(e) => {
                    *tmp = Some(e.file);
                    failure = Some(anyhow::Error::new(e.error).context(format!(
                        "cannot rename the temporary file to {}",
                        target.display()
                    )));
                    break;
                }
            }
        }
        drop(live);
        if let Some(e) = failure {
            return Err(e);
        }
        self.committed = true;
        // Make the renames durable (best effort; not possible on every platform).
        for item in &self.items {
            if let Dest::File { target, .. } = &item.dest {
                if let Some(d) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
                    if let Ok(d) = fs::File::open(d) {
                        let _ = d.sync_all();
                    }
                }
            }
        }
        Ok(())
    }

    /// Create `dir` and its missing ancestors, remembering which were created.
    fn create_dir(&mut self, dir: &Path) -> Result<()> {
        let mut missing = Vec::new();
        let mut d = Some(dir);
        while let Some(p) = d.filter(|p| !p.as_os_str().is_empty() && !p.exists()) {
            missing.push(p.to_path_buf());
            d = p.parent();
        }
        for p in missing.into_iter().rev() {
            fs::create_dir(&p)
                .with_context(|| format!("cannot create directory {}", p.display()))?;
            self.created_dirs.push(p);
        }
        Ok(())
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        let mut live = cleanup::registry();
        for item in &mut self.items {
            if let Dest::File { tmp, .. } = &mut item.dest {
                if let Some(t) = tmp.take() {
                    cleanup::unregister_locked(&mut live, t.path());
                    drop(t); // removes the temporary
                }
            }
        }
        drop(live);
        if !self.committed {
            for d in self.created_dirs.iter().rev() {
                let _ = fs::remove_dir(d);
            }
        }
    }
}

/// The lower-case extension of a path.
pub fn extension_of(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

/// Follow symlinks to the file they name (which may not exist yet).
fn resolve_symlinks(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = fs::read_link(&p)?;
                p = match p.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            _ => return Ok(p),
        }
    }
    bail!("too many levels of symbolic links")
}

/// An absolute path with `.` and `..` resolved lexically (the directory's canonical form when it
/// exists, so that two spellings of one file compare equal).
fn absolute_lexical(p: &Path) -> Result<PathBuf> {
    let name = p.file_name().context("not a file path")?;
    let dir = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let dir = match dir.canonicalize() {
        Ok(d) => d,
        Err(_) => {
            let abs = std::env::current_dir()?.join(&dir);
            let mut out = PathBuf::new();
            for c in abs.components() {
                match c {
                    Component::CurDir => {}
                    Component::ParentDir => {
                        out.pop();
                    }
                    other => out.push(other),
                }
            }
            out
        }
    };
    Ok(dir.join(name))
}

/// Write one file, all or nothing: an [`Outputs`] set of one.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let mut outs = Outputs::new();
    let id = outs.add("output", path, &[])?;
    outs.write(id, write)?;
    outs.commit()
}

/// `write_atomic` for a byte slice.
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| Ok(w.write_all(bytes)?))
}

/// Temporary files are created private (0600); give the output the target's existing permissions,
/// or ordinary file permissions (0644) for a new file.
fn set_output_permissions(tmp: &tempfile::NamedTempFile, target: &Path) {
    let perms = match fs::metadata(target) {
        Ok(m) => m.permissions(),
        Err(_) => {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                fs::Permissions::from_mode(0o644)
            }
            #[cfg(not(unix))]
            {
                return;
            }
        }
    };
    let _ = tmp.as_file().set_permissions(perms);
}
