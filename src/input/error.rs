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
        let inner = e.into_inner();
        let field = if path.is_empty() || path == "." || path == "?" {
            "(document)".to_string()
        } else {
            path
        };
        InputError::new(field, inner.to_string())
    })
}
