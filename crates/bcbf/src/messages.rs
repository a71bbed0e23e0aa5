//! How values are shown in messages: numbers in a short form, and long inputs cut to their first
//! and last bytes with their length, so that an error never repeats a huge input in full.

/// `v` as a message shows it: the shortest round-trip form for ordinary magnitudes, and
/// scientific notation (`6e300`, `1e-12`) below 1e-4 or from 1e6 on, where the plain form would
/// run to hundreds of digits.
pub fn number(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The most bytes of a user's input a message repeats.
pub const MAX_SHOWN: usize = 80;

/// `text` as a message shows it: whole when at most [`MAX_SHOWN`] bytes, otherwise its first and
/// last bytes around `…` with its length (`"abcd…wxyz" (5000000 bytes)`), cut at character
/// boundaries.
pub fn shorten(text: &str) -> String {
    if text.len() <= MAX_SHOWN {
        return text.to_string();
    }
    let half = MAX_SHOWN / 2;
    let mut head = half;
    while !text.is_char_boundary(head) {
        head -= 1;
    }
    let mut tail = text.len() - half;
    while !text.is_char_boundary(tail) {
        tail += 1;
    }
    format!("{}…{} ({} bytes)", &text[..head], &text[tail..], text.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_short() {
        assert_eq!(number(6e300), "6e300");
        assert_eq!(number(1e-12), "1e-12");
        assert_eq!(number(0.01), "0.01");
        assert_eq!(number(100000.0), "100000");
        assert_eq!(number(1e6), "1e6");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::INFINITY), "inf");
        assert_eq!(number(-2.5e-7), "-2.5e-7");
    }

    #[test]
    fn long_text_is_cut_with_its_length() {
        assert_eq!(shorten("short"), "short");
        let long = "a".repeat(50) + &"é".repeat(100) + &"z".repeat(50);
        let cut = shorten(&long);
        assert!(cut.starts_with(&"a".repeat(40)));
        assert!(cut.ends_with(&format!("{} ({} bytes)", "z".repeat(40), long.len())));
        assert!(cut.len() < 120);
    }
}
