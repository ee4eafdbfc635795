//! The checks every command runs on the files it is about to write, before any work: an output is never
//! one of the command's inputs, never written through a symbolic link, never a device node, a FIFO or a
//! folder, and an existing file is replaced only when an earlier run of the same command wrote it and it
//! still holds what was written (its folder's [`MANIFEST`](super::MANIFEST) says so) — or with `--force`.

use std::collections::{BTreeMap, HashMap};
use std::fs::FileType;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};

use super::manifest::{sha256_of, Entry, Manifest, ManifestError, MANIFEST};

/// Why a command may not write a file where it was asked to.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// One file named as two outputs.
    #[error("{} is named as two outputs", path.display())]
    Twice {
        /// The file.
        path: PathBuf,
    },
    /// An output that is one of the command's inputs (or a file of an input folder).
    #[error("{} is also an input of this command ({}); name another file", path.display(), input.display())]
    Input {
        /// The output asked for.
        path: PathBuf,
        /// The input it is.
        input: PathBuf,
    },
    /// An output that is a symbolic link: its target is never written.
    #[error("{} is a symbolic link to {}: name the file itself{}", path.display(), target.display(),
        if *forceable { ", or pass --force to replace the link (its target is left alone)" } else { "" })]
    Symlink {
        /// The link.
        path: PathBuf,
        /// What it points to.
        target: PathBuf,
        /// Whether `--force` would replace the link.
        forceable: bool,
    },
    /// An output that exists and is not a regular file.
    #[error("{} is {kind}, not a regular file; name a file", path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is ("a folder", "a character device"...).
        kind: &'static str,
    },
    /// An existing file that no run of this command wrote.
    #[error("{} exists and `marionette {command}` did not write it ({} does not list it); pass --force to replace it",
        path.display(), manifest.display())]
    NotOurs {
        /// The file.
        path: PathBuf,
        /// The command.
        command: String,
        /// The folder's manifest.
        manifest: PathBuf,
    },
    /// A file another command wrote.
    #[error("{} was written by `marionette {writer}`, not `marionette {command}`; pass --force to replace it", path.display())]
    OtherCommand {
        /// The file.
        path: PathBuf,
        /// The command asking.
        command: String,
        /// The command that wrote it.
        writer: String,
    },
    /// A file this command wrote that has been changed since (taught further, edited).
    #[error("{} has changed since `marionette {command}` wrote it; pass --force to replace it", path.display())]
    Changed {
        /// The file.
        path: PathBuf,
        /// The command.
        command: String,
    },
    /// An output named as the manifest itself.
    #[error("{} is the name of marionette's manifest of outputs; name another file", path.display())]
    Reserved {
        /// The path.
        path: PathBuf,
    },
    /// A file or folder could not be looked at or made.
    #[error("{what} {}", path.display())]
    Io {
        /// What was done.
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The folder's manifest could not be read or written.
    #[error(transparent)]
    Manifest(#[from] ManifestError),
}

/// The outputs of one run of one command, checked before any work and recorded after it.
///
/// ```no_run
/// # use marionette_host::fsutil::Outputs;
/// # fn main() -> Result<(), marionette_host::fsutil::OutputError> {
/// # let (data, train) = (std::path::Path::new("d.jsonl"), std::path::Path::new("train.jsonl"));
/// let mut outputs = Outputs::new("split", false);
/// outputs.input(data)?;
/// outputs.claim(train)?; // fails now if train is data, a link, a device or not split's own
/// // ... compute, then write train with fsutil::write_atomic ...
/// outputs.record()?; // train is split's own from now on
/// # Ok(()) }
/// ```
#[derive(Debug)]
pub struct Outputs {
    command: String,
    force: bool,
    inputs: HashMap<(u64, u64), PathBuf>,
    named: Vec<PathBuf>,
    claimed: Vec<PathBuf>,
}

/// (device, inode): what a path is, whatever it is called.
fn file_id(m: &std::fs::Metadata) -> (u64, u64) {
    (m.dev(), m.ino())
}

fn kind(t: FileType) -> &'static str {
    if t.is_dir() {
        "a folder"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

fn folder_of(path: &Path) -> PathBuf {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf()
}

fn name_of(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Most files an input folder is looked through for (a $1 XML folder holds about 5,000).
const MAX_INPUT_FILES: usize = 1_000_000;

impl Outputs {
    /// The outputs of a run of `command` (the subcommand's name, as the manifest records it); with
    /// `force`, existing files that are not the command's own and symbolic links are replaced (never an
    /// input, never a link's target, never a device node).
    pub fn new(command: &str, force: bool) -> Self {
        Outputs {
            command: command.into(),
            force,
            inputs: HashMap::new(),
            named: Vec::new(),
            claimed: Vec::new(),
        }
    }

    /// Notes an input of the command, a file or a folder (every file under it), so that no output is it.
    /// A path that does not exist is left for the command's own loader to report.
    pub fn input(&mut self, path: &Path) -> Result<&mut Self, OutputError> {
        let meta = match std::fs::metadata(path) {
            Ok(m) => m,
            Err(_) => return Ok(self),
        };
        if !meta.is_dir() {
            self.inputs.insert(file_id(&meta), path.to_path_buf());
            return Ok(self);
        }
        // A folder: every file under it, without following links out of it.
        let mut stack = vec![path.to_path_buf()];
        while let Some(dir) = stack.pop() {
            let entries = std::fs::read_dir(&dir).map_err(|source| OutputError::Io {
                what: "reading the input folder",
                path: dir.clone(),
                source,
            })?;
            for e in entries.flatten() {
                if self.inputs.len() >= MAX_INPUT_FILES {
                    return Ok(self);
                }
                let p = e.path();
                match std::fs::symlink_metadata(&p) {
                    Ok(m) if m.is_dir() => stack.push(p),
                    Ok(m) if m.is_file() => {
                        self.inputs.insert(file_id(&m), p);
                    }
                    Ok(_) => {
                        if let Ok(m) = std::fs::metadata(&p) {
                            self.inputs.insert(file_id(&m), p);
                        }
                    }
                    Err(_) => {}
                }
            }
        }
        Ok(self)
    }

    /// Checks the parts every output shares: named once, not the manifest, not a link, not a device or
    /// folder, not an input. Returns whether the path exists (as a regular file).
    fn check_common(&mut self, path: &Path, forceable: bool) -> Result<bool, OutputError> {
        if self.named.iter().any(|p| p == path) {
            return Err(OutputError::Twice { path: path.into() });
        }
        self.named.push(path.to_path_buf());
        if name_of(path) == MANIFEST {
            return Err(OutputError::Reserved { path: path.into() });
        }
        let meta = match std::fs::symlink_metadata(path) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
            Err(source) => {
                return Err(OutputError::Io {
                    what: "looking at",
                    path: path.into(),
                    source,
                })
            }
        };
        let t = meta.file_type();
        if t.is_symlink() {
            if forceable && self.force {
                // The write renames a new file over the link itself.
                return Ok(false);
            }
            return Err(OutputError::Symlink {
                path: path.into(),
                target: std::fs::read_link(path).unwrap_or_default(),
                forceable,
            });
        }
        if !t.is_file() {
            return Err(OutputError::NotAFile {
                path: path.into(),
                kind: kind(t),
            });
        }
        if let Some(input) = self.inputs.get(&file_id(&meta)) {
            return Err(OutputError::Input {
                path: path.into(),
                input: input.clone(),
            });
        }
        Ok(true)
    }

    /// Checks that the command may write `path` and claims it in its folder's manifest (making the folder
    /// when missing), before any work. An existing file may be replaced when the manifest lists it as
    /// this command's and it holds what was written (or it was being written when a run was killed), or
    /// with `force`.
    pub fn claim(&mut self, path: &Path) -> Result<(), OutputError> {
        let exists = self.check_common(path, true)?;
        let dir = folder_of(path);
        std::fs::create_dir_all(&dir).map_err(|source| OutputError::Io {
            what: "making the folder",
            path: dir.clone(),
            source,
        })?;
        let mut manifest = Manifest::load(&dir)?;
        let name = name_of(path);
        if exists && !self.force {
            match manifest.files.get(&name) {
                None => {
                    return Err(OutputError::NotOurs {
                        path: path.into(),
                        command: self.command.clone(),
                        manifest: dir.join(MANIFEST),
                    })
                }
                Some(e) if e.command != self.command => {
                    return Err(OutputError::OtherCommand {
                        path: path.into(),
                        command: self.command.clone(),
                        writer: e.command.clone(),
                    })
                }
                Some(Entry {
                    sha256: Some(sha), ..
                }) if *sha != sha256_of(path)? => {
                    return Err(OutputError::Changed {
                        path: path.into(),
                        command: self.command.clone(),
                    })
                }
                Some(_) => {}
            }
        }
        manifest.files.insert(
            name,
            Entry {
                command: self.command.clone(),
                sha256: None,
            },
        );
        manifest.save(&dir)?;
        self.claimed.push(path.to_path_buf());
        Ok(())
    }

    /// Checks a file the command updates in place (a memory taught further, its journal): not an input,
    /// not a symbolic link, not a device node or folder. The manifest is not involved: replacing it is
    /// what the command is for.
    pub fn claim_in_place(&mut self, path: &Path) -> Result<(), OutputError> {
        self.check_common(path, false).map(|_| ())
    }

    /// Records what every claimed file holds now as this command's output, so that a later run may
    /// replace it (a claimed file the command did not write is left out).
    pub fn record(&self) -> Result<(), OutputError> {
        let mut by_dir: BTreeMap<PathBuf, Vec<&Path>> = BTreeMap::new();
        for p in &self.claimed {
            by_dir.entry(folder_of(p)).or_default().push(p);
        }
        for (dir, paths) in by_dir {
            let mut manifest = Manifest::load(&dir)?;
            for p in paths {
                let name = name_of(p);
                if std::fs::symlink_metadata(p).is_ok_and(|m| m.is_file()) {
                    let entry = Entry {
                        command: self.command.clone(),
                        sha256: Some(sha256_of(p)?),
                    };
                    manifest.files.insert(name, entry);
                } else {
                    manifest.files.remove(&name);
                }
            }
            manifest.save(&dir)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_killed_before_it_recorded_leaves_its_outputs_its_own() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("memory.json");
        let mut first = Outputs::new("demo", false);
        first.claim(&p).unwrap();
        std::fs::write(&p, "half").unwrap();
        // Killed here: no record. The next run may replace it, and records it.
        let mut second = Outputs::new("demo", false);
        second.claim(&p).unwrap();
        std::fs::write(&p, "whole").unwrap();
        second.record().unwrap();
        // Taught further by hand: no longer demo's.
        std::fs::write(&p, "taught further").unwrap();
        let e = Outputs::new("demo", false).claim(&p).unwrap_err();
        assert!(matches!(e, OutputError::Changed { .. }), "{e}");
        assert!(matches!(
            Outputs::new("eval", false).claim(&p).unwrap_err(),
            OutputError::OtherCommand { .. }
        ));
        assert_eq!(std::fs::read(&p).unwrap(), b"taught further");
        Outputs::new("demo", true).claim(&p).unwrap();
    }

    #[test]
    fn the_manifest_is_never_an_output_and_a_foreign_one_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let manifest = dir.path().join(MANIFEST);
        assert!(matches!(
            Outputs::new("split", true).claim(&manifest).unwrap_err(),
            OutputError::Reserved { .. }
        ));
        std::fs::write(&manifest, "not json").unwrap();
        let e = Outputs::new("split", false)
            .claim(&dir.path().join("a.jsonl"))
            .unwrap_err();
        assert!(
            matches!(e, OutputError::Manifest(ManifestError::Parse { .. })),
            "{e}"
        );
    }

    #[test]
    fn a_file_inside_an_input_folder_is_an_input() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("s01")).unwrap();
        let log = dir.path().join("s01/check01.xml");
        std::fs::write(&log, "<Gesture/>").unwrap();
        let mut o = Outputs::new("eval", true);
        o.input(dir.path()).unwrap();
        assert!(matches!(
            o.claim(&log).unwrap_err(),
            OutputError::Input { .. }
        ));
    }
}
