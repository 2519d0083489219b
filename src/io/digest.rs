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

/// The file at `path`, in its `role`, described by size and digest.
pub fn describe(role: &str, path: &Path) -> InputFile {
    let measured = std::fs::File::open(path).and_then(sha256);
    let (bytes, sha256, unreadable) = match measured {
        Ok((bytes, hex)) => (Some(bytes), Some(hex), None),
        Err(e) => (None, None, Some(e.to_string())),
    };
    InputFile {
        role: role.into(),
        path: path.to_path_buf(),
        bytes,
        sha256,
        unreadable,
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
        assert_eq!(read, describe("mesh:femur", &path));
        assert_eq!(read.bytes, Some(70_000));
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_missing_file_says_why() {
        let missing = describe("landmarks", Path::new("/nonexistent/landmarks.csv"));
        assert_eq!(missing.bytes, None);
        assert!(missing.unreadable.is_some());
    }
}
