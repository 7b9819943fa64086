//! Reading the files a user names (scenarios, worlds, heads, map_server
//! YAML, node configs): regular files only, of bounded size, and parser
//! messages short enough to read.

use std::io::{Error, ErrorKind, Read};
use std::path::Path;

/// The largest text file read, bytes: every config and head this project
/// writes is far smaller, and `/dev/zero` or a mistyped log file should be
/// named, not read until memory runs out.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;

/// Longest line of a parser message kept, characters: TOML and YAML
/// parsers echo the offending line, which may be the whole file.
const MAX_MESSAGE_LINE: usize = 200;

/// Fails unless `path` is an existing regular file, saying what it is instead.
pub fn check_regular(path: &Path) -> Result<std::fs::Metadata, Error> {
    let meta = std::fs::metadata(path)?;
    if meta.is_dir() {
        return Err(Error::new(ErrorKind::InvalidInput, "is a folder, not a file"));
    }
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, "is not a regular file (a device or a pipe?)"));
    }
    Ok(meta)
}

/// Reads a UTF-8 text file of at most [`MAX_TEXT_BYTES`].
pub fn read_text(path: &Path) -> Result<String, Error> {
    let meta = check_regular(path)?;
    let too_big = || Error::new(ErrorKind::InvalidData, format!("is larger than {MAX_TEXT_BYTES} bytes"));
    if meta.len() > MAX_TEXT_BYTES {
        return Err(too_big());
    }
    // The file may grow between the check and the read.
    let mut bytes = Vec::new();
    std::fs::File::open(path)?.take(MAX_TEXT_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_TEXT_BYTES {
        return Err(too_big());
    }
    String::from_utf8(bytes).map_err(|e| {
        Error::new(ErrorKind::InvalidData, format!("is not UTF-8 text (byte {})", e.utf8_error().valid_up_to()))
    })
}

/// A parser's message with every line cut to a readable length.
pub fn short_message(message: &str) -> String {
    message
        .lines()
        .map(|line| match line.char_indices().nth(MAX_MESSAGE_LINE) {
            Some((cut, _)) => format!("{}…", &line[..cut]),
            None => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folders_devices_big_and_binary_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let e = read_text(dir.path()).unwrap_err().to_string();
        assert!(e.contains("folder"), "{e}");
        let e = read_text(Path::new("/dev/zero")).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let big = dir.path().join("big.toml");
        std::fs::File::create(&big).unwrap().set_len(MAX_TEXT_BYTES + 1).unwrap();
        let e = read_text(&big).unwrap_err().to_string();
        assert!(e.contains("larger than"), "{e}");
        let bin = dir.path().join("bin.toml");
        std::fs::write(&bin, [b'a', 0xff, b'b']).unwrap();
        let e = read_text(&bin).unwrap_err().to_string();
        assert!(e.contains("UTF-8") && e.contains("byte 1"), "{e}");
        let ok = dir.path().join("ok.toml");
        std::fs::write(&ok, "a = 1\n").unwrap();
        assert_eq!(read_text(&ok).unwrap(), "a = 1\n");
    }

    #[test]
    fn long_message_lines_are_cut() {
        let long = format!("line 1\n{}\nend", "[".repeat(100_000));
        let short = short_message(&long);
        assert!(short.len() < 500, "{}", short.len());
        assert!(short.starts_with("line 1\n") && short.ends_with("…\nend"));
        assert_eq!(short_message("ünïcode"), "ünïcode");
    }
}
