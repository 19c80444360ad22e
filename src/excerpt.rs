//! Foreign text made safe to print: what a user's file or bus holds reaches a terminal or log
//! only as a short excerpt with its control characters escaped, so an error cannot dump a file,
//! and a crafted DBC or log cannot drive the terminal (escape sequences) or forge lines.

/// The longest excerpt an error quotes, in characters (before escaping).
pub const EXCERPT_CHARS: usize = 60;

/// `text` with every control character (and the DEL and C1 ranges) escaped as Rust does
/// (`\n`, `\u{1b}`); printable text, including non-ASCII, kept as it is.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// At most [`EXCERPT_CHARS`] characters of `text`, escaped, with `…` where it was cut.
pub fn excerpt(text: &str) -> String {
    excerpt_n(text, EXCERPT_CHARS)
}

/// [`excerpt`] with another cap: for a message that quotes a few short pieces (a parser's
/// "expected one of …").
pub fn excerpt_n(text: &str, max_chars: usize) -> String {
    let mut chars = text.chars();
    let head: String = chars.by_ref().take(max_chars).collect();
    let cut = chars.next().is_some();
    let mut out = escape(&head);
    if cut {
        out.push('…');
    }
    out
}

/// [`excerpt`] of bytes that may not be UTF-8 (invalid sequences shown as U+FFFD).
pub fn excerpt_bytes(bytes: &[u8]) -> String {
    // Only the head is decoded: a huge line costs no more than its excerpt.
    let head = &bytes[..bytes.len().min(EXCERPT_CHARS * 4)];
    let text = String::from_utf8_lossy(head);
    let cut = bytes.len() > head.len() || text.chars().count() > EXCERPT_CHARS;
    let mut out = excerpt(&text);
    if cut && !out.ends_with('…') {
        out.push('…');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped_printable_kept() {
        assert_eq!(escape("a\u{1b}[2Jb\nc"), "a\\u{1b}[2Jb\\nc");
        assert_eq!(escape("Druck °C ü"), "Druck °C ü");
        assert_eq!(escape("\u{9b}x\u{7f}"), "\\u{9b}x\\u{7f}");
    }

    #[test]
    fn excerpts_are_short_and_marked_when_cut() {
        let long = "x".repeat(10_000);
        let e = excerpt(&long);
        assert_eq!(e.chars().count(), EXCERPT_CHARS + 1);
        assert!(e.ends_with('…'));
        assert_eq!(excerpt("short"), "short");
        let b = excerpt_bytes(&vec![0u8; 1 << 20]);
        assert!(b.len() < 8 * EXCERPT_CHARS, "{}", b.len());
        assert!(b.ends_with('…'));
        assert_eq!(excerpt_bytes(b"ok"), "ok");
    }
}
