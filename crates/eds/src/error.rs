//! What can be wrong with a description file, and what is merely odd about it.

use std::fmt;
use std::path::PathBuf;

/// A description that cannot be read; every variant but `Io` names the 1-based line.
#[derive(Debug, thiserror::Error)]
pub enum EdsError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why reading failed.
        source: std::io::Error,
    },
    /// A control character (other than tab, CR, LF) where text was expected.
    #[error("line {line}: control character U+{code:04X}: expected text")]
    ControlCharacter {
        /// The line.
        line: usize,
        /// The character's code point.
        code: u32,
    },
    /// A `[` without its `]`.
    #[error("line {line}: section header `{text}` is not closed: expected `]`")]
    UnclosedSection {
        /// The line.
        line: usize,
        /// The line's text.
        text: String,
    },
    /// Something other than a comment after a section header.
    #[error("line {line}: `{text}` has text after `]`: expected nothing or a `;` comment")]
    TextAfterSection {
        /// The line.
        line: usize,
        /// The line's text.
        text: String,
    },
    /// `[]`.
    #[error("line {line}: empty section name `[]`")]
    EmptySectionName {
        /// The line.
        line: usize,
    },
    /// A line that is neither a header, a key, a comment nor blank.
    #[error("line {line}: `{text}` is neither `[section]` nor `key=value`")]
    NotKeyValue {
        /// The line.
        line: usize,
        /// The line's text.
        text: String,
    },
    /// `=value` with nothing before the `=`.
    #[error("line {line}: `{text}` has no key before `=`")]
    EmptyKey {
        /// The line.
        line: usize,
        /// The line's text.
        text: String,
    },
    /// A key before the first section header.
    #[error("line {line}: key `{key}` comes before any `[section]` header")]
    KeyOutsideSection {
        /// The line.
        line: usize,
        /// The key.
        key: String,
    },
    /// A value that does not parse as what its key needs.
    #[error("line {line}: [{section}] {key}={value}: {problem}")]
    InvalidValue {
        /// The line.
        line: usize,
        /// The section, as written.
        section: String,
        /// The key, as written.
        key: String,
        /// The value, as written.
        value: String,
        /// What is wrong and what was expected.
        problem: String,
    },
    /// A key the section must have.
    #[error("line {line}: [{section}] has no {key}=: {why}")]
    MissingKey {
        /// The section header's line.
        line: usize,
        /// The section, as written.
        section: String,
        /// The missing key.
        key: &'static str,
        /// Why the key is needed.
        why: &'static str,
    },
    /// A `[xxxxsubyy]` section without its `[xxxx]`.
    #[error(
        "line {line}: [{section}] has no object section [{index:04X}]: expected one for its sub-objects"
    )]
    OrphanSubObject {
        /// The sub-object section's line.
        line: usize,
        /// The sub-object section, as written.
        section: String,
        /// The object index.
        index: u16,
    },
    /// A `[xxxxsubyy]` section for an object that has no sub-objects.
    #[error(
        "line {line}: [{section}] is a sub-object of {object_type} object 0x{index:04X}: expected an ARRAY or RECORD"
    )]
    SubObjectOfVariable {
        /// The sub-object section's line.
        line: usize,
        /// The sub-object section, as written.
        section: String,
        /// The object index.
        index: u16,
        /// The object's type.
        object_type: crate::ObjectType,
    },
    /// An ARRAY or RECORD without sub-index 0.
    #[error(
        "line {line}: [{section}] is {object_type} but has no [{section}sub0]: expected sub 0 to hold the number of entries"
    )]
    MissingSubZero {
        /// The object section's line.
        line: usize,
        /// The object section, as written.
        section: String,
        /// The object's type.
        object_type: crate::ObjectType,
    },
    /// A file with no object sections at all.
    #[error("no object sections ([1000], [1018sub1], ...): expected a CiA 306 description")]
    NoObjects,
}

impl EdsError {
    /// The 1-based line the error is on (`None` for I/O errors and a file without objects).
    pub fn line(&self) -> Option<usize> {
        match self {
            EdsError::Io { .. } | EdsError::NoObjects => None,
            EdsError::ControlCharacter { line, .. }
            | EdsError::UnclosedSection { line, .. }
            | EdsError::TextAfterSection { line, .. }
            | EdsError::EmptySectionName { line }
            | EdsError::NotKeyValue { line, .. }
            | EdsError::EmptyKey { line, .. }
            | EdsError::KeyOutsideSection { line, .. }
            | EdsError::InvalidValue { line, .. }
            | EdsError::MissingKey { line, .. }
            | EdsError::OrphanSubObject { line, .. }
            | EdsError::SubObjectOfVariable { line, .. }
            | EdsError::MissingSubZero { line, .. } => Some(*line),
        }
    }
}

/// Something a real file does that the reader tolerated; `line` is 1-based (0: the whole file).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Warning {
    /// The line.
    pub line: usize,
    /// What was tolerated and how it was read.
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            f.write_str(&self.message)
        } else {
            write!(f, "line {}: {}", self.line, self.message)
        }
    }
}
