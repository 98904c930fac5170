//! Every input file is read through here (issue 32): regular files only, and a size bound per
//! kind, both checked before anything is opened or read.
//!
//! A FIFO given as a scenario blocked forever at `open`, `/dev/zero` read about 1 GiB before
//! failing, a directory gave the OS's words without the file's role. Here a FIFO, a device,
//! a socket or a directory is refused by what it is, and a file above its kind's bound by its
//! size and the bound. Files that are read as a stream (logs, CSV contours) are checked for
//! being regular files; the text files below are read whole and bounded.

use std::path::Path;

/// The most rows of a cycle log a command reads (`fit-predictor`, `calibrate`, `plot`): about
/// 2.2 h at 4 ms, 6.7 h at 12 ms, held in memory within a few hundred MB.
pub const MAX_LOG_ROWS: usize = 2_000_000;
/// The most rows `identify` regresses on (its regression matrices hold every row): 13 min at
/// 4 ms; an excitation is a minute long.
pub const MAX_IDENTIFY_ROWS: usize = 200_000;
/// The most sensor samples `fit-predictor` and `calibrate` read (one per sample, not per cycle).
pub const MAX_SAMPLE_ROWS: usize = 2_000_000;

/// The refusal of a table `name` longer than `bound` rows (read as a stream: refused at row
/// `bound + 1`, before more is held), for `what`.
pub fn too_many_rows(name: &str, bound: usize, what: &str) -> String {
    format!(
        "{name}: more than {bound} rows{what}: at most {bound} are read (held in memory); cut the log to the part to use, e.g. `head -n {} {name} > part.csv` (a drive log's `#` event lines do not count)",
        bound + 1
    )
}

/// What a file is for; each kind has its size bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A scenario (`outerloop run`, `sweep`, `certify`, a drive config's cell).
    Scenario,
    /// A drive configuration.
    DriveConfig,
    /// A learned artifact (feedforward parameters, eq. 19 coefficients).
    Artifact,
    /// A robot description.
    Urdf,
    /// A log or CSV table, read as a stream (no size bound here).
    Table,
}

impl Kind {
    /// The largest file of this kind that is read, bytes (`None`: streamed, unbounded here).
    pub fn max_bytes(self) -> Option<u64> {
        match self {
            Kind::Scenario | Kind::DriveConfig | Kind::Artifact => Some(16 << 20),
            Kind::Urdf => Some(64 << 20),
            Kind::Table => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Kind::Scenario => "scenario",
            Kind::DriveConfig => "drive config",
            Kind::Artifact => "artifact",
            Kind::Urdf => "URDF",
            Kind::Table => "log/table",
        }
    }
}

/// Refuses anything but a regular file of at most the kind's bound; its size in bytes.
pub fn check(path: &Path, kind: Kind) -> Result<u64, String> {
    let shown = path.display();
    let meta = std::fs::metadata(path).map_err(|e| format!("{shown}: cannot read: {e}"))?;
    let ft = meta.file_type();
    if !ft.is_file() {
        let what = if ft.is_dir() {
            "a directory"
        } else {
            special(&ft)
        };
        return Err(format!(
            "{shown}: is {what}, not a regular file ({} files must be regular files)",
            kind.name()
        ));
    }
    if let Some(max) = kind.max_bytes()
        && meta.len() > max
    {
        return Err(format!(
            "{shown}: {} bytes, above the bound of {} MiB for {} files",
            meta.len(),
            max >> 20,
            kind.name()
        ));
    }
    Ok(meta.len())
}

#[cfg(unix)]
fn special(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_char_device() || ft.is_block_device() {
        "a device"
    } else if ft.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

#[cfg(not(unix))]
fn special(_: &std::fs::FileType) -> &'static str {
    "not a file"
}

/// Reads a text file of `kind` whole, after [`check`].
pub fn read_text(path: &Path, kind: Kind) -> Result<String, String> {
    check(path, kind)?;
    std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_files_and_large_files_are_refused_by_what_they_are() {
        let dir = std::env::temp_dir().join(format!("outerloop-input-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = read_text(&dir, Kind::Scenario).unwrap_err();
        assert!(
            e.contains("is a directory") && e.contains("scenario"),
            "{e}"
        );
        #[cfg(unix)]
        {
            let e = read_text(Path::new("/dev/zero"), Kind::Urdf).unwrap_err();
            assert!(e.contains("is a device"), "{e}");
            let fifo = dir.join("fifo");
            let made = std::process::Command::new("mkfifo").arg(&fifo).status();
            if made.is_ok_and(|s| s.success()) {
                // Would block forever at open: refused before.
                let e = read_text(&fifo, Kind::Artifact).unwrap_err();
                assert!(e.contains("is a FIFO"), "{e}");
                let e = check(&fifo, Kind::Table).unwrap_err();
                assert!(e.contains("is a FIFO"), "{e}");
            }
        }
        let big = dir.join("big.toml");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(Kind::Artifact.max_bytes().unwrap() + 1).unwrap();
        let e = read_text(&big, Kind::Artifact).unwrap_err();
        assert!(e.contains("above the bound of 16 MiB"), "{e}");
        let small = dir.join("small.toml");
        std::fs::write(&small, "a = 1\n").unwrap();
        assert_eq!(read_text(&small, Kind::Scenario).unwrap(), "a = 1\n");
        let e = read_text(&dir.join("missing.toml"), Kind::Scenario).unwrap_err();
        assert!(e.contains("missing.toml: cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
