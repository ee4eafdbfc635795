//! The manifest an output folder keeps of the files marionette wrote into it: which command wrote each and
//! what it held (SHA-256), so that a later run replaces only its own earlier outputs, unchanged since.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The manifest's file name in an output folder.
pub const MANIFEST: &str = ".marionette-outputs.json";

/// Why a folder's manifest could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// The manifest (or a file it describes) could not be read or written.
    #[error("{what} {}", path.display())]
    Io {
        /// What was done.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The manifest is not one marionette wrote.
    #[error("{} is not a manifest of marionette's outputs (remove it, and pass --force for the files it was to list)", path.display())]
    Parse {
        /// The manifest.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
}

/// One file marionette wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// The subcommand that wrote it (`split`, `eval`, `demo`...).
    pub command: String,
    /// SHA-256 of its bytes when the command finished with it; `None` while it is being written (a run
    /// killed meanwhile left it as its own, to be replaced by the next run).
    pub sha256: Option<String>,
}

/// The manifest of one folder.
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct Manifest {
    /// What this file is, for whoever finds it.
    #[serde(default)]
    pub about: String,
    /// By file name.
    pub files: BTreeMap<String, Entry>,
}

const ABOUT: &str = "Files marionette wrote into this folder. A later run of the same command replaces a \
                     file listed here only while it holds what was written (sha256); any other file needs --force.";

impl Manifest {
    /// The manifest of `dir` (empty when it has none).
    pub fn load(dir: &Path) -> Result<Self, ManifestError> {
        let path = dir.join(MANIFEST);
        match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map_err(|source| ManifestError::Parse { path, source }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(ManifestError::Io {
                what: "reading",
                path,
                source,
            }),
        }
    }

    /// Writes it into `dir`, atomically.
    pub fn save(&mut self, dir: &Path) -> Result<(), ManifestError> {
        self.about = ABOUT.into();
        let path = dir.join(MANIFEST);
        let bytes = serde_json::to_vec_pretty(self).expect("a manifest serialises");
        super::write_atomic(&path, &bytes).map_err(|source| ManifestError::Io {
            what: "writing",
            path,
            source,
        })
    }
}

/// SHA-256 of a file's bytes, in hex.
pub fn sha256_of(path: &Path) -> Result<String, ManifestError> {
    let err = |source| ManifestError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(err)?;
    let mut hash = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf).map_err(err)?;
        if n == 0 {
            break;
        }
        hash.update(&buf[..n]);
    }
    Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
}
