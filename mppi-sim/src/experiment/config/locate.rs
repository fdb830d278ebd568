//! Where in an experiment file a key or an error is: lines and dotted field names.

use std::path::Path;

use super::ConfigError;

/// 1-based line of the first `key = ...` inside `[section]` (top level for `""`).
pub fn locate(source: &str, section: &str, key: &str) -> Option<usize> {
    let mut current = String::new();
    for (i, raw) in source.lines().enumerate() {
        let line = raw.trim();
        if let Some(rest) = line.strip_prefix('[') {
            current = rest.trim_end_matches(']').trim().to_string();
            continue;
        }
        if current == section && line.split_once('=').is_some_and(|(k, _)| k.trim() == key) {
            return Some(i + 1);
        }
    }
    None
}

/// 1-based line of byte `offset` in `source`.
pub fn line_of(source: &str, offset: usize) -> usize {
    source
        .get(..offset.min(source.len()))
        .map_or(1, |s| s.bytes().filter(|&b| b == b'\n').count() + 1)
}

/// The dotted field whose value covers byte `offset` (`controller.rollouts`): the last
/// `key = ...` at or before that line in its section (a value may span lines), or the section
/// itself for an offset on its header. `None` before any key.
pub fn field_at(source: &str, offset: usize) -> Option<String> {
    let target = line_of(source, offset);
    let mut section = String::new();
    let mut field = None;
    for raw in source.lines().take(target) {
        // Comments never hold a key (a `#` inside a key's string value is after its `=`).
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') && !line.contains('=') {
            section = line
                .trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string();
            field = (!section.is_empty()).then(|| section.clone());
            continue;
        }
        if let Some((key, _)) = line.split_once('=') {
            let key = key.trim().trim_matches('"');
            if !key.is_empty() {
                field = Some(if section.is_empty() {
                    key.to_string()
                } else {
                    format!("{section}.{key}")
                });
            }
        }
    }
    field
}

/// A `toml` parse error of `source` as a [`ConfigError`]: the line and the field of its span.
pub fn toml_error(source: &str, path: &Path, e: &toml::de::Error) -> ConfigError {
    ConfigError {
        path: path.to_path_buf(),
        line: e.span().map(|s| line_of(source, s.start)),
        field: e.span().and_then(|s| field_at(source, s.start)),
        message: e.message().trim().to_string(),
    }
}
