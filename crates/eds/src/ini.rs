//! The INI layer of CiA 306: sections of `key=value` lines, each remembered with its line number.

use std::collections::HashMap;

use crate::error::{EdsError, Warning};

/// One `key=value` line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Key {
    /// The key as written in the file.
    pub name: String,
    /// The value, trimmed of surrounding whitespace, otherwise verbatim.
    pub value: String,
    /// The 1-based line the key is on.
    pub line: usize,
}

/// One `[section]` with its keys; keys are looked up case-insensitively.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Section {
    /// The section name as first written in the file, without brackets.
    pub name: String,
    /// The 1-based line of the (first) header.
    pub line: usize,
    keys: Vec<Key>,
    by_lower: HashMap<String, usize>,
}

impl Section {
    fn new(name: String, line: usize) -> Section {
        Section {
            name,
            line,
            keys: Vec::new(),
            by_lower: HashMap::new(),
        }
    }

    /// Look up a key, ignoring ASCII case.
    pub fn get(&self, key: &str) -> Option<&Key> {
        self.by_lower
            .get(&key.to_ascii_lowercase())
            .and_then(|&i| self.keys.get(i))
    }

    /// The keys in file order (a duplicated key appears once, with its last value).
    pub fn keys(&self) -> impl Iterator<Item = &Key> {
        self.keys.iter()
    }

    fn insert(&mut self, key: Key, warnings: &mut Vec<Warning>) {
        let lower = key.name.to_ascii_lowercase();
        match self.by_lower.get(&lower) {
            Some(&i) => {
                if let Some(old) = self.keys.get_mut(i) {
                    warnings.push(Warning {
                        line: key.line,
                        message: format!(
                            "[{}] {} repeated (first on line {}); the later value {:?} wins",
                            self.name, key.name, old.line, key.value
                        ),
                    });
                    *old = key;
                }
            }
            None => {
                self.by_lower.insert(lower, self.keys.len());
                self.keys.push(key);
            }
        }
    }
}

/// The sections of a file in the order of their first header, looked up case-insensitively.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Sections {
    list: Vec<Section>,
    by_lower: HashMap<String, usize>,
}

impl Sections {
    /// Look up a section, ignoring ASCII case.
    pub fn get(&self, name: &str) -> Option<&Section> {
        self.by_lower
            .get(&name.to_ascii_lowercase())
            .and_then(|&i| self.list.get(i))
    }

    /// All sections in file order.
    pub fn iter(&self) -> impl Iterator<Item = &Section> {
        self.list.iter()
    }
}

/// Split `text` into sections; a repeated section is merged into the first, later keys winning.
pub fn parse(text: &str, warnings: &mut Vec<Warning>) -> Result<Sections, EdsError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut sections = Sections::default();
    let mut current: Option<usize> = None;
    for (n, raw) in text.split('\n').enumerate() {
        let line = n + 1;
        let raw = raw.strip_suffix('\r').unwrap_or(raw);
        if let Some(c) = raw
            .chars()
            .find(|&c| c.is_control() && c != '\t' && !('\u{80}'..='\u{9f}').contains(&c))
        {
            return Err(EdsError::ControlCharacter {
                line,
                code: u32::from(c),
            });
        }
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with(';') {
            continue;
        }
        if let Some(rest) = trimmed.strip_prefix('[') {
            let Some((name, after)) = rest.split_once(']') else {
                return Err(EdsError::UnclosedSection {
                    line,
                    text: trimmed.to_string(),
                });
            };
            let after = after.trim();
            if !after.is_empty() && !after.starts_with(';') {
                return Err(EdsError::TextAfterSection {
                    line,
                    text: trimmed.to_string(),
                });
            }
            let name = name.trim();
            if name.is_empty() {
                return Err(EdsError::EmptySectionName { line });
            }
            let lower = name.to_ascii_lowercase();
            match sections.by_lower.get(&lower) {
                Some(&i) => {
                    let first = sections.list.get(i).map_or(0, |s| s.line);
                    warnings.push(Warning {
                        line,
                        message: format!(
                            "[{name}] repeated (first on line {first}); its keys are merged, later values winning"
                        ),
                    });
                    current = Some(i);
                }
                None => {
                    let i = sections.list.len();
                    sections.by_lower.insert(lower, i);
                    sections.list.push(Section::new(name.to_string(), line));
                    current = Some(i);
                }
            }
            continue;
        }
        let Some((key, value)) = trimmed.split_once('=') else {
            return Err(EdsError::NotKeyValue {
                line,
                text: trimmed.to_string(),
            });
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(EdsError::EmptyKey {
                line,
                text: trimmed.to_string(),
            });
        }
        let Some(section) = current.and_then(|i| sections.list.get_mut(i)) else {
            return Err(EdsError::KeyOutsideSection {
                line,
                key: key.to_string(),
            });
        };
        section.insert(
            Key {
                name: key.to_string(),
                value: value.trim().to_string(),
                line,
            },
            warnings,
        );
    }
    Ok(sections)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_sections_ignore_case_and_whitespace() {
        let mut w = Vec::new();
        let s = parse(
            "\u{feff}[FileInfo]\r\n  fileName \t= a.eds \r\n\r\n; c\r\n",
            &mut w,
        )
        .unwrap();
        let key = s.get("FILEINFO").unwrap().get("FileName").unwrap();
        assert_eq!((key.value.as_str(), key.line), ("a.eds", 2));
        assert!(w.is_empty());
    }

    #[test]
    fn repeated_sections_merge_and_warn() {
        let mut w = Vec::new();
        let s = parse("[a]\nx=1\ny=2\n[A]\nX=3\n", &mut w).unwrap();
        let a = s.get("a").unwrap();
        assert_eq!(a.get("x").unwrap().value, "3");
        assert_eq!(a.get("y").unwrap().value, "2");
        assert_eq!(w.len(), 2);
        assert_eq!(w[0].line, 4);
        assert_eq!(w[1].line, 5);
    }

    #[test]
    fn broken_lines_name_their_line() {
        let mut w = Vec::new();
        let e = parse("[a]\nx=1\n[b\n", &mut w).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 3: section header `[b` is not closed: expected `]`"
        );
        let e = parse("[a]\nx=1\nParameterNam", &mut w).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 3: `ParameterNam` is neither `[section]` nor `key=value`"
        );
        let e = parse("x=1\n", &mut w).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 1: key `x` comes before any `[section]` header"
        );
    }
}
