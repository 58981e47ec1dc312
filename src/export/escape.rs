//! Escaping of provenance strings for each target syntax.
//!
//! Provenance strings (objective, optimiser, timestamps) come from users and
//! are copied into comments and literals of generated code. A newline would
//! end a comment and turn the rest into code, `*/` would close a C comment,
//! a bidi override makes rustc refuse the file (`text_direction_codepoint_*`
//! lints are deny-by-default) and hides code from reviewers. So every writer
//! goes through one of these functions, and the tests feed them hostile
//! strings and compile or parse the result.

use std::fmt::Write;

/// Characters that must never appear raw in a generated line: controls
/// (newline, CR, NUL, DEL, C1), Unicode line/paragraph separators, bidi
/// controls, the BOM and the non-characters U+FFFE/U+FFFF.
pub(crate) fn is_hazard(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{061C}'
                | '\u{200E}'
                | '\u{200F}'
                | '\u{2028}'
                | '\u{2029}'
                | '\u{202A}'..='\u{202E}'
                | '\u{2066}'..='\u{2069}'
                | '\u{FEFF}'
                | '\u{FFFE}'
                | '\u{FFFF}'
        )
}

/// Text for a one-line comment in any language: `\` doubles and hazards
/// become `\u{XXXX}`, so the line cannot end early and the escape is
/// unambiguous to a reader.
pub(crate) fn comment(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\\\"),
            c if is_hazard(c) => write!(out, "\\u{{{:04X}}}", c as u32).unwrap(),
            c => out.push(c),
        }
    }
    out
}

/// [`comment`] text that also cannot open or close a C block comment
/// (GCC's `-Wcomment`, in `-Wall`, rejects a nested `/*`) nor hold a
/// trigraph (`??/` is a backslash before C23, and one at the end of a line
/// splices the next; GCC's `-Wtrigraphs` warns of any in a comment that
/// would change it).
pub(crate) fn c_comment(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in comment(s).chars() {
        // [`comment`] doubled every original `\`, so `\/`, `\*` and `\?`
        // read unambiguously as an escaped `/`, `*` or `?`.
        match (out.chars().last(), c) {
            (Some('*'), '/') => out.push_str("\\/"),
            (Some('/'), '*') => out.push_str("\\*"),
            (Some('?'), '?') => out.push_str("\\?"),
            _ => out.push(c),
        }
    }
    out
}

/// A C string literal with the same bytes as `s` (UTF-8). Everything outside
/// printable ASCII is a three-digit octal escape: unlike `\x`, octal escapes
/// stop after three digits, so a following digit cannot join them. `?` is
/// escaped so no trigraph can form under `-std=c99`.
pub(crate) fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for b in s.bytes() {
        match b {
            b'"' => out.push_str("\\\""),
            b'\\' => out.push_str("\\\\"),
            b'?' => out.push_str("\\?"),
            0x20..=0x7E => out.push(b as char),
            _ => write!(out, "\\{b:03o}").unwrap(),
        }
    }
    out.push('"');
    out
}

/// A double-quoted string in the common backslash syntax of Rust, TOML and
/// YAML, which differ only in how they spell a Unicode escape.
fn backslash_quoted(s: &str, unicode: impl Fn(&mut String, u32)) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if is_hazard(c) => unicode(&mut out, c as u32),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A Rust string literal equal to `s`.
pub(crate) fn rust_string(s: &str) -> String {
    backslash_quoted(s, |out, c| write!(out, "\\u{{{c:x}}}").unwrap())
}

/// A TOML basic string equal to `s`.
pub(crate) fn toml_string(s: &str) -> String {
    backslash_quoted(s, |out, c| write!(out, "\\u{c:04X}").unwrap())
}

/// A YAML double-quoted scalar equal to `s`. Besides hazards, YAML forbids
/// raw non-printable characters (C1 controls, U+FFFE/U+FFFF) and folds raw
/// line breaks (including U+0085, U+2028, U+2029); all are in [`is_hazard`].
pub(crate) fn yaml_string(s: &str) -> String {
    // YAML's \u escape is spelled as TOML's.
    toml_string(s)
}

/// Markdown text that renders as `s` itself: ASCII punctuation that
/// CommonMark gives meaning to is backslash-escaped (escaping any ASCII
/// punctuation is allowed), hazards are shown as `\u{XXXX}`.
pub(crate) fn markdown(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' | '`' | '*' | '_' | '[' | ']' | '<' | '>' | '|' | '~' | '&' | '#' | '!' | '$' => {
                out.push('\\');
                out.push(c);
            }
            c if is_hazard(c) => write!(out, "\\u{{{:04X}}}", c as u32).unwrap(),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comment_text_stays_on_one_line() {
        let s = comment("a\nb\r\u{2028}c\\\u{202E}");
        assert_eq!(s, "a\\u{000A}b\\u{000D}\\u{2028}c\\\\\\u{202E}");
        assert!(!s.chars().any(is_hazard));
    }

    #[test]
    fn c_comment_cannot_close_or_nest() {
        let s = c_comment("x */ y /* z **/ w/");
        assert!(!s.contains("*/") && !s.contains("/*"), "{s}");
        assert_eq!(s, "x *\\/ y /\\* z **\\/ w/");
        let s = c_comment("trial??/ ok??? ?");
        assert!(!s.contains("??"), "{s}");
        assert_eq!(s, "trial?\\?/ ok?\\?\\? ?");
    }

    #[test]
    fn c_string_escapes_bytes_as_octal() {
        assert_eq!(c_string("a\"b\\?\n1é"), "\"a\\\"b\\\\\\?\\0121\\303\\251\"");
    }

    #[test]
    fn rust_string_escapes_bidi_and_controls() {
        assert_eq!(rust_string("\u{202E}\"\0"), "\"\\u{202e}\\\"\\u{0}\"");
    }

    #[test]
    fn markdown_escapes_punctuation() {
        assert_eq!(markdown("a_b*|<x>"), "a\\_b\\*\\|\\<x\\>");
    }
}
