//! JSON that people write (objective, gains and scenario files, request
//! bodies), read into a [`serde_json::Value`] with one rule more than
//! `serde_json`'s: an object may name each key once.
//!
//! `serde_json` keeps the last of two equal keys, so
//! `{"budget": 500, "budget": 50000}` would tune with the second budget,
//! and a gains file that sets a gain twice would fly its later value:
//! which one the author meant is not for the reader to guess. And where
//! `serde_json` refuses a number no double holds (`1e400`) with a line and
//! a column, this names the field, as every other refused value is named.
//! Files that quadtune writes itself (checkpoints, run directories) are read with
//! `serde_json` directly.

use std::cell::RefCell;
use std::fmt;

use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

use crate::names::one_line;

/// Why a text is not a JSON document this module accepts.
#[derive(Debug)]
pub enum Error {
    /// Not JSON (`serde_json`'s error, with its line and column).
    Syntax(serde_json::Error),
    /// JSON, but with a value at `path` that this module refuses.
    Value {
        /// Where, as the field paths of quadtune's messages spell it
        /// (`optimizer.budget`, `scenarios[1].name`), on one line; a key
        /// that is not a plain name is quoted (`"a.b"`, `""`); `""` is the
        /// document itself. A repeated key `""` is named by the object
        /// holding it.
        path: String,
        /// What is wrong there.
        problem: Problem,
    },
}

/// What is wrong with the value of an [`Error::Value`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Problem {
    /// An object names the path's last key twice (`empty`: the key is
    /// `""`, and the path names the object).
    DuplicateKey {
        /// Whether the key is `""`.
        empty: bool,
    },
    /// A number no double holds (`1e400`): `serde_json` refuses it, and
    /// its message gives a line and column but no field.
    OutOfRange,
}

impl Problem {
    /// What to say of the path, after it (`budget: ...`) or after "the
    /// document" / "the body" where the path is empty.
    pub fn message(self) -> &'static str {
        match self {
            Problem::DuplicateKey { empty: true } => {
                "has the key \"\" twice; each key may appear once in an object, so that which value counts is not a guess"
            }
            Problem::DuplicateKey { empty: false } => {
                "is given twice in its object; each key may appear once, so that which value counts is not a guess"
            }
            Problem::OutOfRange => {
                "is a number out of range: beyond ±1.8e308, the most a double holds"
            }
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Syntax(e) => write!(f, "{e}"),
            Error::Value { path, problem } => {
                let message = problem.message();
                if path.is_empty() {
                    write!(f, "the document {message}")
                } else {
                    write!(f, "{path}: {message}")
                }
            }
        }
    }
}

impl std::error::Error for Error {}

/// Parses `text` as one JSON document whose objects name each key once.
///
/// # Errors
///
/// [`Error::Syntax`] as `serde_json::from_str` would give it (nesting
/// deeper than its 128 levels included); [`Error::Value`] for the first
/// repeated key in document order ([`Problem::DuplicateKey`]) or a number
/// out of a double's range ([`Problem::OutOfRange`]), which `serde_json`
/// refuses too but without saying which field holds it.
pub fn from_str(text: &str) -> Result<Value, Error> {
    from_slice(text.as_bytes())
}

/// [`from_str`] of bytes (which must be UTF-8, as for `serde_json`).
///
/// # Errors
///
/// As [`from_str`].
pub fn from_slice(bytes: &[u8]) -> Result<Value, Error> {
    let marks = Marks::default();
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let node = Node {
        at: &Path::Root,
        marks: &marks,
    };
    match node.deserialize(&mut de) {
        Ok(value) => {
            de.end().map_err(Error::Syntax)?;
            Ok(value)
        }
        Err(e) => Err(match marks.duplicate.into_inner() {
            Some((path, empty)) => Error::Value {
                path,
                problem: Problem::DuplicateKey { empty },
            },
            // serde_json's `ErrorCode::NumberOutOfRange`, which it does not
            // expose but by its text (pinned by a test).
            None if e.to_string().starts_with("number out of range") => Error::Value {
                path: marks.failed.into_inner().unwrap_or_default(),
                problem: Problem::OutOfRange,
            },
            None => Error::Syntax(e),
        }),
    }
}

/// What the reader notes on its way out of a failed parse.
#[derive(Default)]
struct Marks {
    /// A repeated key's path and whether the key is `""`: the parse ends
    /// with a bare error, which [`from_slice`] replaces.
    duplicate: RefCell<Option<(String, bool)>>,
    /// The innermost value whose reading failed (the first to note it),
    /// for an error that is about a value, not about the text's syntax.
    failed: RefCell<Option<String>>,
}

impl Marks {
    /// Notes `at` as the failed value unless one inside it was noted first.
    fn fail<E>(&self, at: &Path<'_>, e: E) -> E {
        self.failed
            .borrow_mut()
            .get_or_insert_with(|| at.to_string());
        e
    }
}

/// Where a value sits in the document, built only as deep as the reader
/// has gone and spelt out only for an error.
enum Path<'a> {
    Root,
    Key(&'a Path<'a>, &'a str),
    Index(&'a Path<'a>, usize),
}

impl fmt::Display for Path<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Path::Root => Ok(()),
            Path::Key(Path::Root, key) => f.write_str(&segment(key)),
            Path::Key(parent, key) => write!(f, "{parent}.{}", segment(key)),
            Path::Index(parent, i) => write!(f, "{parent}[{i}]"),
        }
    }
}

/// A key as a part of a path: as it is when it is a plain name (letters,
/// digits, `_`, `-`), else quoted as a JSON string (`""`, `"a.b"`), so that
/// a path names one place; one line either way.
fn segment(key: &str) -> String {
    let plain = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_alphanumeric() || c == '_' || c == '-');
    if plain {
        key.to_owned()
    } else {
        one_line(serde_json::to_string(key).unwrap_or_default())
    }
}

/// One value being read, at `at`.
#[derive(Clone, Copy)]
struct Node<'a> {
    at: &'a Path<'a>,
    marks: &'a Marks,
}

impl<'de> DeserializeSeed<'de> for Node<'_> {
    type Value = Value;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Node<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("any JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }

    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        // JSON has no non-finite numbers; serde_json's own `Value` maps
        // them to null the same way.
        Ok(Number::from_f64(v).map_or(Value::Null, Value::Number))
    }

    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }

    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }

    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::new();
        loop {
            let at = Path::Index(self.at, items.len());
            let node = Node { at: &at, ..self };
            match seq
                .next_element_seed(node)
                .map_err(|e| self.marks.fail(&at, e))?
            {
                Some(v) => items.push(v),
                None => return Ok(Value::Array(items)),
            }
        }
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut object = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let value = {
                let at = Path::Key(self.at, &key);
                if object.contains_key(&key) {
                    // A key "" is named by its object, as the message says.
                    let path = if key.is_empty() {
                        self.at.to_string()
                    } else {
                        at.to_string()
                    };
                    *self.marks.duplicate.borrow_mut() = Some((path, key.is_empty()));
                    return Err(de::Error::custom("duplicate key"));
                }
                map.next_value_seed(Node { at: &at, ..self })
                    .map_err(|e| self.marks.fail(&at, e))?
            };
            object.insert(key, value);
        }
        Ok(Value::Object(object))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn duplicate(text: &str) -> Option<String> {
        match from_str(text) {
            Err(Error::Value {
                path,
                problem: Problem::DuplicateKey { empty },
            }) => {
                assert_eq!(empty, text.contains(r#""": 2"#), "{text}");
                Some(path)
            }
            _ => None,
        }
    }

    #[test]
    fn documents_read_as_serde_json_reads_them() {
        for text in [
            r#"{"a": 1, "b": [1, -2, 3.5, 1e300, 18446744073709551615, -9223372036854775808]}"#,
            r#"{"s": "\u00e9\n", "t": true, "f": false, "n": null, "o": {}, "e": []}"#,
            "[1, 2, [3, {\"x\": 0.1}]]",
            "  42 ",
            r#""text""#,
            "0.30000000000000004",
        ] {
            let ours = from_str(text).unwrap();
            let theirs: Value = serde_json::from_str(text).unwrap();
            assert_eq!(ours, theirs, "{text}");
        }
    }

    #[test]
    fn a_repeated_key_is_named_by_its_path() {
        assert_eq!(
            duplicate(r#"{"budget": 5, "budget": 6}"#).as_deref(),
            Some("budget")
        );
        assert_eq!(
            duplicate(r#"{"optimizer": {"name": "cmaes", "budget": 1, "budget": 1}}"#).as_deref(),
            Some("optimizer.budget"),
            "the same value twice is refused too"
        );
        assert_eq!(
            duplicate(r#"{"scenarios": [{"name": "a"}, {"name": "b", "mass": 1, "name": "c"}]}"#)
                .as_deref(),
            Some("scenarios[1].name")
        );
        assert_eq!(
            duplicate(r#"[[{"k": 1}], [{"k": 1, "k": 2}]]"#).as_deref(),
            Some("[1][0].k")
        );
        // A key that is not a plain name is quoted, one line, so that the
        // path names one place; a repeated "" is named by its object.
        assert_eq!(
            duplicate("{\"a\": {\"x\\ny\": 1, \"x\\ny\": 2}}").as_deref(),
            Some(r#"a."x\ny""#)
        );
        assert_eq!(
            duplicate(r#"{"a.b": {"c": 1, "c": 2}}"#).as_deref(),
            Some(r#""a.b".c"#)
        );
        assert_eq!(
            duplicate(r#"{"": {"x": 1, "x": 2}}"#).as_deref(),
            Some(r#""".x"#)
        );
        assert_eq!(
            duplicate(r#"{"a": {"": {"b": 1, "b": 2}}}"#).as_deref(),
            Some(r#"a."".b"#)
        );
        assert_eq!(
            duplicate(r#"{"k\u2028y": 1, "k\u2028y": 2}"#).as_deref(),
            Some(r#""k\u{2028}y""#)
        );
        assert_eq!(duplicate(r#"{"a": {"": 1, "": 2}}"#).as_deref(), Some("a"));
        assert_eq!(duplicate(r#"{"": 1, "": 2}"#).as_deref(), Some(""));
        // The same key in two objects is two keys.
        assert!(from_str(r#"{"a": {"k": 1}, "b": {"k": 1}}"#).is_ok());
        // The first repeat in document order is the one named.
        assert_eq!(
            duplicate(r#"{"a": {"x": 1, "x": 2}, "a": 3}"#).as_deref(),
            Some("a.x")
        );
        let e = from_str(r#"{"budget": 5, "budget": 6}"#).unwrap_err();
        assert_eq!(
            e.to_string(),
            "budget: is given twice in its object; each key may appear once, so that which value counts is not a guess"
        );
        let e = from_str(r#"{"": 1, "": 2}"#).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("the document has the key \"\" twice"),
            "{e}"
        );
    }

    #[test]
    fn a_number_out_of_range_is_named_by_its_path() {
        let at = |text: &str| match from_str(text) {
            Err(Error::Value {
                path,
                problem: Problem::OutOfRange,
            }) => Some(path),
            other => panic!("{text}: {other:?}"),
        };
        assert_eq!(at(r#"{"budget": 1e400}"#).as_deref(), Some("budget"));
        assert_eq!(
            at(r#"{"a": 1, "optimizer": {"sigma0": -2e308}}"#).as_deref(),
            Some("optimizer.sigma0")
        );
        assert_eq!(
            at(r#"{"gains": {"kp": [1, 2, 1e999]}}"#).as_deref(),
            Some("gains.kp[2]")
        );
        assert_eq!(at("[[0], [1, 1e400]]").as_deref(), Some("[1][1]"));
        assert_eq!(at("1e400").as_deref(), Some(""));
        let e = from_str(r#"{"budget": 1e400}"#).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("budget: is a number out of range"),
            "{e}"
        );
        // The largest double and a number that rounds to 0 are numbers.
        let v = from_str(r#"{"a": 1.7976931348623157e308, "b": 1e-400}"#).unwrap();
        assert_eq!(v["a"], f64::MAX);
        assert_eq!(v["b"], 0.0);
    }

    #[test]
    fn syntax_errors_are_serde_jsons_own() {
        for text in ["", "{", "{\"a\": 1,}", "[1] [2]", "{\"a\": 1} x", "nul"] {
            let ours = from_str(text).unwrap_err();
            let theirs = serde_json::from_str::<Value>(text).unwrap_err();
            match ours {
                Error::Syntax(e) => assert_eq!(e.to_string(), theirs.to_string(), "{text:?}"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
        // Past serde_json's recursion limit: its error, not a stack overflow.
        let deep = "[".repeat(100_000);
        assert!(matches!(from_str(&deep), Err(Error::Syntax(_))));
    }
}
