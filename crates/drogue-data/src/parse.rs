//! Strict JSON and YAML deserialisation with the file, line, column and field in errors.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::{DataError, Result};

/// Read a whole file as UTF-8 text, without a leading byte-order mark (editors on Windows
/// write one).
pub(crate) fn read_text(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|source| DataError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

/// The message of a serde_json error without its trailing " at line L column C".
fn bare_message(error: &serde_json::Error) -> String {
    let text = error.to_string();
    match text.rfind(" at line ") {
        Some(i) => text[..i].to_string(),
        None => text,
    }
}

/// Deserialise JSON text; `line_offset` is added to reported lines (for JSON lines files).
pub(crate) fn from_json<T: DeserializeOwned>(
    path: &Path,
    text: &str,
    line_offset: usize,
) -> Result<T> {
    let mut deserializer = serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut deserializer).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        DataError::Syntax {
            path: path.to_path_buf(),
            line: inner.line() + line_offset,
            column: inner.column(),
            field,
            message: bare_message(&inner),
        }
    })?;
    deserializer.end().map_err(|inner| DataError::Syntax {
        path: path.to_path_buf(),
        line: inner.line() + line_offset,
        column: inner.column(),
        field: String::new(),
        message: bare_message(&inner),
    })?;
    Ok(value)
}

/// Deserialise YAML text (one document).
pub(crate) fn from_yaml<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T> {
    let deserializer = serde_norway::Deserializer::from_str(text);
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        let (line, column) = inner
            .location()
            .map(|l| (l.line(), l.column()))
            .unwrap_or((1, 1));
        let mut message = inner.to_string();
        if let Some(i) = message.find(" at line ") {
            message.truncate(i);
        }
        DataError::Syntax {
            path: path.to_path_buf(),
            line,
            column,
            field,
            message,
        }
    })
}

/// Which of the supported text formats a file is, by its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TextFormat {
    Json,
    Yaml,
}

pub(crate) fn format_of(path: &Path, expected: &'static str) -> Result<TextFormat> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("json") => Ok(TextFormat::Json),
        Some("yaml" | "yml") => Ok(TextFormat::Yaml),
        _ => Err(DataError::UnsupportedFormat {
            path: path.to_path_buf(),
            expected,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_byte_order_mark_is_not_part_of_the_text() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        std::fs::write(&p, "\u{feff}{\"a\": 1}").unwrap();
        let v: serde_json::Value = from_json(&p, &read_text(&p).unwrap(), 0).unwrap();
        assert_eq!(v["a"], 1);
    }
}
