//! SHA-256 digests (FIPS 180-4, the `sha2` crate) of the files a run reads, so that its outputs
//! name the exact inputs they came from: the same digests, the same inputs, the same outputs.

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::Serialize;
use sha2::{Digest, Sha256};

/// One input file of a run as it was when the run read it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputFile {
    /// What the pipeline file names it as: `labels`, `mask:<tissue>`, `landmarks`, `insertions`.
    pub role: String,
    pub path: PathBuf,
    /// Its size (bytes) and SHA-256 (64 hex digits), or why it could not be read (the stage
    /// that needs it says so as an error; a command that does not need it goes on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bytes: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unreadable: Option<String>,
}

/// Size and SHA-256 of everything `reader` yields.
pub fn sha256(mut reader: impl Read) -> std::io::Result<(u64, String)> {
    let mut hasher = Sha256::new();
    let mut buffer = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        let n = reader.read(&mut buffer)?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
        bytes += n as u64;
    }
    let hex = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    Ok((bytes, hex))
}

/// The file at `path`, in its `role`, described by the size and digest of `bytes`: what the
/// run read of it and went on with.
pub fn of_bytes(role: &str, path: &Path, bytes: &[u8]) -> InputFile {
    let (size, hex) = sha256(bytes).expect("reading from memory");
    InputFile {
        role: role.into(),
        path: path.to_path_buf(),
        bytes: Some(size),
        sha256: Some(hex),
        unreadable: None,
    }
}

/// A run's input files, each read once at the start: the readers parse the very bytes that
/// are digested, so a file changed while the run goes on cannot be described wrongly.
#[derive(Debug, Default)]
pub struct ReadFiles {
    /// `(role, path, bytes or why they could not be read)`, in the order given.
    files: Vec<(String, PathBuf, Result<Vec<u8>, String>)>,
}

impl ReadFiles {
    /// Read every `(role, path)` (as `Pipeline::input_files` lists them).
    pub fn read(files: &[(String, PathBuf)]) -> Self {
        let files = files
            .iter()
            .map(|(role, path)| {
                let contents = std::fs::read(path).map_err(|e| e.to_string());
                (role.clone(), path.clone(), contents)
            })
            .collect();
        Self { files }
    }

    /// Each file's size and digest, or why it could not be read, in the order read.
    pub fn describe(&self) -> Vec<InputFile> {
        self.files
            .iter()
            .map(|(role, path, contents)| match contents {
                Ok(bytes) => of_bytes(role, path, bytes),
                Err(why) => InputFile {
                    role: role.clone(),
                    path: path.clone(),
                    bytes: None,
                    sha256: None,
                    unreadable: Some(why.clone()),
                },
            })
            .collect()
    }

    /// The bytes read of `path`, or why they could not be read (an I/O error's text). A path
    /// that was not among those read is read now.
    pub fn bytes(&self, path: &Path) -> Result<std::borrow::Cow<'_, [u8]>, String> {
        match self.files.iter().find(|(_, p, _)| p == path) {
            Some((_, _, Ok(bytes))) => Ok(bytes.as_slice().into()),
            Some((_, _, Err(why))) => Err(why.clone()),
            None => std::fs::read(path)
                .map(Into::into)
                .map_err(|e| e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FIPS 180-2 appendix B's examples, one of them longer than the read buffer.
    #[test]
    fn the_standards_examples() {
        assert_eq!(
            sha256(&b"abc"[..]).unwrap(),
            (
                3,
                "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad".into()
            )
        );
        let million_a = vec![b'a'; 1_000_000];
        assert_eq!(
            sha256(&million_a[..]).unwrap().1,
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"
        );
    }

    /// A file described from the bytes a run read of it is the file described from disk.
    #[test]
    fn bytes_read_are_described_as_the_file() {
        let path = std::env::temp_dir().join(format!("kneeprep-digest-{}", std::process::id()));
        let bytes = vec![7u8; 70_000];
        std::fs::write(&path, &bytes).unwrap();
        let read = of_bytes("mesh:femur", &path, &bytes);
        let on_disk = sha256(std::fs::File::open(&path).unwrap()).unwrap();
        assert_eq!(
            (read.bytes, read.sha256),
            (Some(on_disk.0), Some(on_disk.1))
        );
        assert_eq!(read.bytes, Some(70_000));
        std::fs::remove_file(&path).unwrap();
    }

    /// Read once: the bytes handed out and described are those of the first read, however
    /// the file changes after; an unreadable file is described with the reason it gives.
    #[test]
    fn files_are_read_once_and_described_as_read() {
        let path = std::env::temp_dir().join(format!("kneeprep-read-{}", std::process::id()));
        std::fs::write(&path, b"first").unwrap();
        let missing = PathBuf::from("/nonexistent/insertions.csv");
        let read = ReadFiles::read(&[
            ("labels".into(), path.clone()),
            ("insertions".into(), missing.clone()),
        ]);
        std::fs::write(&path, b"changed").unwrap();
        assert_eq!(read.bytes(&path).unwrap().as_ref(), b"first");
        let described = read.describe();
        assert_eq!(described[0], of_bytes("labels", &path, b"first"));
        let read_again = ReadFiles::read(&[("labels".into(), path.clone())]);
        assert_ne!(described[0], read_again.describe()[0]);
        let why = read.bytes(&missing).unwrap_err();
        assert_eq!(described[1].unreadable.as_deref(), Some(why.as_str()));
        assert_eq!((described[1].bytes, &described[1].sha256), (None, &None));
        std::fs::remove_file(&path).unwrap();
        assert!(read.bytes(&path).is_ok(), "what was read stays");
    }

    #[test]
    fn a_missing_file_says_why() {
        let missing = &ReadFiles::read(&[(
            "landmarks".into(),
            PathBuf::from("/nonexistent/landmarks.csv"),
        )])
        .describe()[0];
        assert_eq!(missing.bytes, None);
        assert!(missing.unreadable.is_some());
    }
}
