//! The unit under test, as a config names it (`[unit]`: serial, part number, revision), and the
//! one rule every identity text follows (a unit's serial, a station's or operator's name): it
//! goes into recordings, reports and the ledger, and is printed, so it is short and printable.

/// The unit a config describes (a twin fitted to one unit's firings is that unit's config).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Unit {
    pub serial: String,
    pub part_number: Option<String>,
    pub revision: Option<String>,
}

/// The longest identity text, in characters.
pub const MAX_IDENTITY_CHARS: usize = 64;

/// Why `text` cannot name a unit, station or operator, if it cannot: empty, longer than
/// [`MAX_IDENTITY_CHARS`], blank at either end, or holding a control character.
pub fn identity_refused(text: &str) -> Option<String> {
    if text.is_empty() {
        Some("is empty".into())
    } else if text.chars().count() > MAX_IDENTITY_CHARS {
        Some(format!("is longer than {MAX_IDENTITY_CHARS} characters"))
    } else if text.trim() != text {
        Some("begins or ends with white space".into())
    } else if text.chars().any(char::is_control) {
        Some(format!("holds a control character ({})", crate::excerpt::excerpt(text)))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identities_are_short_printable_and_trimmed() {
        assert_eq!(identity_refused("SN-0042"), None);
        assert_eq!(identity_refused("Bench 2 (hall B)"), None);
        assert!(identity_refused("").is_some());
        assert!(identity_refused(" SN").is_some());
        assert!(identity_refused("SN\u{1b}[2J").unwrap().contains("\\u{1b}"));
        assert!(identity_refused(&"x".repeat(65)).is_some());
        assert_eq!(identity_refused(&"é".repeat(64)), None);
    }
}
