//! The errors of the models crate: a model key whose value cannot be used, and a map that
//! cannot be built. Callers match on them; the messages are for people.

/// A model key whose value cannot be used: the dotted key and what is wrong with it (with the
/// valid range).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("key `{key}`: {message}")]
pub struct KeyError {
    pub key: String,
    pub message: String,
}

impl KeyError {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        KeyError {
            key: key.into(),
            message: message.into(),
        }
    }

    /// A problem of the value as a whole, for the caller to place (`within`).
    pub fn value(message: impl Into<String>) -> Self {
        Self::new("", message)
    }

    /// The same error for a key inside table `table`: `frac_bits` inside `lod.lambda` is
    /// `lod.lambda.frac_bits`; a problem of the whole value is the table's own.
    pub fn within(self, table: &str) -> Self {
        let key = match (table.is_empty(), self.key.is_empty()) {
            (true, _) => self.key,
            (false, true) => table.to_string(),
            (false, false) => format!("{table}.{}", self.key),
        };
        KeyError { key, ..self }
    }
}

/// A map (a bump field's pyramid, an environment map) that cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MapError {
    #[error("{map} {width}×{height}: dimensions must be powers of two")]
    NotPowerOfTwo {
        map: &'static str,
        width: u32,
        height: u32,
    },
    #[error("{map} {width}×{height}: {given} texels given")]
    WrongLength {
        map: &'static str,
        width: u32,
        height: u32,
        given: usize,
    },
    #[error("{map}: texel {index} has value {value}, not a finite non-negative radiance")]
    BadTexel {
        map: &'static str,
        index: usize,
        value: f32,
    },
    #[error(transparent)]
    Key(#[from] KeyError),
}
