//! `InputError`: bad user input, always naming the field (JSON path) at fault. Maps to exit code 2.

/// A problem with user input. `field` is a JSON path such as `material.thickness` or
/// `clamps[1].region`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct InputError {
    pub field: String,
    pub reason: String,
}

impl InputError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Parses JSON text into `T`, reporting the path of a field with the wrong type or a syntax error
/// with its line and column.
pub fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, InputError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string();
        let field = if path.is_empty() || path == "." || path == "?" {
            None
        } else {
            Some(path)
        };
        // A document told apart by its keys ([`from_value_nested`]) carries its own inner path.
        match inner
            .strip_prefix(NESTED)
            .and_then(|r| r.split_once(NESTED))
        {
            Some((sub, reason)) => {
                let field = match field {
                    None => sub.to_string(),
                    Some(f) if sub.starts_with('[') => format!("{f}{sub}"),
                    Some(f) => format!("{f}.{sub}"),
                };
                InputError::new(field, reason)
            }
            None => InputError::new(field.unwrap_or_else(|| "(document)".into()), inner),
        }
    })
}

/// Delimits the inner JSON path in the message of an error raised by [`from_value_nested`].
const NESTED: char = '\u{1f}';

/// Deserializes `T` out of a JSON value that a hand-written `Deserialize` has taken apart (a
/// document told apart by its keys, such as the mold or the draping), keeping the path of the
/// field at fault inside it: [`parse_json`] joins it to the outer path, so the error names
/// `mold.vertices[1][2]`, not just `mold`.
pub(crate) fn from_value_nested<T: serde::de::DeserializeOwned, E: serde::de::Error>(
    v: serde_json::Value,
) -> Result<T, E> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let reason = e.into_inner().to_string();
        if path.is_empty() || path == "." || path == "?" {
            E::custom(reason)
        } else {
            E::custom(format!("{NESTED}{path}{NESTED}{reason}"))
        }
    })
}
