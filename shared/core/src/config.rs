//! Configuration files shipped in `config/` and embedded in the binary, so that a built-in
//! name works without the checkout, while a path to a user's own TOML works as well.

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;
use std::path::Path;

/// Parses TOML into `T` and checks it with `validate`; errors name `path` and the field.
pub fn parse_toml<T: DeserializeOwned>(text: &str, path: &Path, validate: impl Fn(&T) -> std::result::Result<(), String>) -> Result<T> {
    let value: T = toml::from_str(text).map_err(|e| Error::config(path, e.to_string()))?;
    validate(&value).map_err(|m| Error::config(path, m))?;
    Ok(value)
}

/// Reads a TOML file with [`parse_toml`].
pub fn load_toml<T: DeserializeOwned>(path: &Path, validate: impl Fn(&T) -> std::result::Result<(), String>) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_toml(&text, path, validate)
}

/// A family of embedded TOML presets, e.g. the sensor profiles of `config/sensors/`.
pub struct Presets {
    /// What one preset is, for messages ("sensor profile").
    pub kind: &'static str,
    /// Folder under `config/` the presets come from (for error locations).
    pub dir: &'static str,
    /// `(name, TOML text)`.
    pub entries: &'static [(&'static str, &'static str)],
}

impl Presets {
    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.entries.iter().map(|(n, _)| *n)
    }

    /// Parses the preset `name_or_path`, or else the TOML file at that path.
    pub fn load<T>(&self, name_or_path: &str, parse: impl Fn(&str, &Path) -> Result<T>) -> Result<T> {
        if let Some((_, text)) = self.entries.iter().find(|(n, _)| *n == name_or_path) {
            return parse(text, Path::new(&format!("config/{}/{name_or_path}.toml", self.dir)));
        }
        let path = Path::new(name_or_path);
        if path.exists() {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            return parse(&text, path);
        }
        Err(Error::Invalid(format!(
            "unknown {} '{name_or_path}' (built-in: {}; or give a TOML file)",
            self.kind,
            self.names().collect::<Vec<_>>().join(", ")
        )))
    }
}
