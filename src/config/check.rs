//! The checking vocabulary shared by the config and the campaign plan: allowed ranges, the
//! context that turns a span or a `--set` into a [`Location`], and the field path of a serde
//! error, so every error names the file, the line and the field.

use super::overrides::Override;
use super::params::Range as Interval;
use super::raw::Num;
use super::ConfigError;
use crate::excerpt::{excerpt, excerpt_n};
use std::fmt;
use std::ops::Range;
use toml::Spanned;

/// Where a config error is.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    Line {
        file: String,
        line: usize,
    },
    Override(String),
    File(String),
    /// A typed config changed by a program (`BenchConfig::with`), not by its file.
    Changed {
        origin: String,
        change: String,
    },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line { file, line } => write!(f, "{file}:{line}"),
            Location::Override(s) => write!(f, "--set {s}"),
            Location::File(file) => write!(f, "{file}"),
            Location::Changed { origin, change } => write!(f, "{origin} with {change}"),
        }
    }
}

/// Allowed range of a number with its unit, for checks and messages.
#[derive(Clone, Copy)]
pub(crate) struct Allowed {
    pub(crate) range: Interval,
    pub(crate) unit: &'static str,
}

impl fmt::Display for Allowed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.range)?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

pub(crate) struct Ctx<'a> {
    pub(crate) origin: &'a str,
    pub(crate) text: &'a str,
    pub(crate) overrides: &'a [Override],
}

impl Ctx<'_> {
    fn line_of(&self, span: &Range<usize>) -> usize {
        let end = span.start.min(self.text.len());
        self.text[..end].bytes().filter(|&b| b == b'\n').count() + 1
    }

    fn location(&self, field: &str, span: Option<&Range<usize>>) -> Location {
        let base = field.split('[').next().unwrap_or(field);
        if let Some(o) = self.overrides.iter().find(|o| o.key == base) {
            return Location::Override(o.to_string());
        }
        match span {
            Some(s) => Location::Line {
                file: self.origin.to_string(),
                line: self.line_of(s),
            },
            None => Location::File(self.origin.to_string()),
        }
    }

    pub(crate) fn err(&self, field: &str, span: Option<&Range<usize>>, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            location: self.location(field, span),
            field: field.to_string(),
            message: message.into(),
        }
    }

    pub(crate) fn num(&self, v: &Num, field: &str, allowed: Allowed) -> Result<f64, ConfigError> {
        let x = *v.get_ref();
        if allowed.range.contains(x) {
            Ok(x)
        } else {
            Err(self.err(
                field,
                Some(&v.span()),
                format!("{x} is out of range: allowed is {allowed}"),
            ))
        }
    }

    pub(crate) fn count(&self, v: &Spanned<i64>, field: &str, max: i64) -> Result<u32, ConfigError> {
        let x = *v.get_ref();
        if (0..=max).contains(&x) {
            Ok(x as u32)
        } else {
            Err(self.err(
                field,
                Some(&v.span()),
                format!("{x} is out of range: allowed is 0..={max}"),
            ))
        }
    }
}

/// The name inside a table header line (`[bus]`, `[bus]  # the launcher's`), if it is one.
fn table_header(line: &str) -> Option<&str> {
    let t = line.trim();
    let rest = t.strip_prefix('[')?;
    // A comment after the header: from the first `#` outside a quoted key.
    let mut quote = None;
    let end = rest
        .char_indices()
        .find(|&(_, c)| {
            match (quote, c) {
                (None, '"' | '\'') => quote = Some(c),
                (Some(q), c) if c == q => quote = None,
                (None, '#') => return true,
                _ => {}
            }
            false
        })
        .map_or(rest.len(), |(i, _)| i);
    rest[..end].trim_end().strip_suffix(']').map(str::trim)
}

/// Field path (`section.key`) of the key on the error's line, for serde errors.
pub(crate) fn field_at(text: &str, span: &Range<usize>) -> String {
    let start = span.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    let section = text[..line_start].lines().rev().find_map(table_header).unwrap_or("");
    let t = line.trim();
    if let Some(h) = table_header(t) {
        return h.to_string();
    }
    // A comment or blank line (serde points at the document's start for a missing table) is no
    // key: the field is the section's.
    let t = if t.starts_with('#') { "" } else { t };
    let key = t.split('=').next().unwrap_or("").trim();
    match (section.is_empty(), key.is_empty()) {
        (_, true) => section.to_string(),
        (true, false) => key.to_string(),
        (false, false) => format!("{section}.{key}"),
    }
}

/// The field a TOML parse error is about: where its span points, and for a missing field the
/// field itself (`missing field `uav`` at the document's start is `uav`, not the first line).
pub(crate) fn error_field(text: &str, span: Option<Range<usize>>, message: &str) -> String {
    let at = span.map(|s| field_at(text, &s)).unwrap_or_default();
    let missing = message
        .strip_prefix("missing field `")
        .and_then(|m| m.split('`').next())
        .filter(|m| !m.is_empty());
    match (missing, at.is_empty()) {
        (Some(m), true) => m.to_string(),
        (Some(m), false) => format!("{at}.{m}"),
        (None, _) => at,
    }
}

/// A TOML syntax error in a file that should be a `kind`, located. Inside a table (a `[header]`
/// above it) it names the table and key, when they are plain words; otherwise the file is "not
/// a {kind}", with no field and nothing of the file quoted.
pub(crate) fn syntax_error(ctx: &Ctx<'_>, kind: &str, span: Option<Range<usize>>, message: &str) -> ConfigError {
    let message = excerpt_n(message.trim(), MESSAGE_CHARS);
    let at = span.as_ref().map_or(0, |s| s.start.min(ctx.text.len()));
    let line_start = ctx.text[..at].rfind('\n').map_or(0, |i| i + 1);
    let in_table = ctx.text[..line_start].lines().any(|l| table_header(l).is_some());
    let field = span.as_ref().map(|s| field_at(ctx.text, s)).unwrap_or_default();
    let plain = !field.is_empty()
        && field
            .split('.')
            .all(|w| !w.is_empty() && w.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-'));
    if in_table && plain {
        ctx.err(&field, span.as_ref(), format!("TOML syntax: {message}"))
    } else {
        ctx.err("", span.as_ref(), format!("not a {kind} (TOML): {message}"))
    }
}

/// The longest parser message an error repeats (it may quote the file's keys and values).
const MESSAGE_CHARS: usize = 300;

/// The error of a file that did not deserialise as a `kind`: a syntax error as
/// [`syntax_error`]; otherwise the field it is about and the message, escaped and bounded.
pub(crate) fn toml_error(ctx: &Ctx<'_>, kind: &str, e: &toml::de::Error) -> ConfigError {
    if let Err(syntax) = ctx.text.parse::<toml::Table>() {
        return syntax_error(ctx, kind, syntax.span(), syntax.message());
    }
    let field = excerpt(&error_field(ctx.text, e.span(), e.message()));
    ctx.err(&field, e.span().as_ref(), excerpt_n(e.message().trim(), MESSAGE_CHARS))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_is_named_in_its_table_also_after_a_commented_header() {
        let text = "[signals.state]   # the launcher's\nmessage = \"X\"\ninvert = true\n";
        let at = text.find("invert").unwrap();
        assert_eq!(field_at(text, &(at..at + 6)), "signals.state.invert");
        let text = "[bus] # the bus\n[\"a#b\"]\nk = 1\n[[trial]] # one\nx = 2\n";
        let at = text.find("k =").unwrap();
        assert_eq!(field_at(text, &(at..at + 1)), "\"a#b\".k");
        let at = text.find("x =").unwrap();
        assert_eq!(field_at(text, &(at..at + 1)), "[trial].x");
        assert_eq!(table_header("  [bus]#c"), Some("bus"));
        assert_eq!(table_header("key = [1]"), None);
    }
}
