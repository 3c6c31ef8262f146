//! Exact, allocation-free parsing of the numbers in text event files.
//!
//! Timestamps are decimal seconds; they are converted to integer microseconds digit by
//! digit (rounded half up at the seventh decimal) instead of through `f64`, because an
//! absolute time such as `1506117890.123456` has 16 significant digits, more than `f64`
//! carries exactly. Written by hand rather than with a float-parsing crate for that reason.

/// Parses a decimal number of seconds into microseconds. Accepts an optional sign, digits,
/// an optional fraction and an optional exponent (the exponent form goes through `f64`).
/// Returns the value and the number of bytes consumed; `None` for what is not such a
/// number or lies beyond [`crate::MAX_TIME_US`] (`1e300`, `1e13`, `9223372036854.775807`).
pub(crate) fn parse_seconds_us(s: &[u8]) -> Option<(i64, usize)> {
    let mut i = 0;
    let neg = match s.first() {
        Some(b'-') => {
            i += 1;
            true
        }
        Some(b'+') => {
            i += 1;
            false
        }
        _ => false,
    };
    let int_start = i;
    let mut int: i64 = 0;
    while let Some(&c) = s.get(i) {
        if !c.is_ascii_digit() {
            break;
        }
        int = int.checked_mul(10)?.checked_add((c - b'0') as i64)?;
        i += 1;
    }
    let mut frac: i64 = 0;
    let mut frac_digits = 0;
    let mut round_up = false;
    let mut any_frac = false;
    if s.get(i) == Some(&b'.') {
        i += 1;
        while let Some(&c) = s.get(i) {
            if !c.is_ascii_digit() {
                break;
            }
            any_frac = true;
            if frac_digits < 6 {
                frac = frac * 10 + (c - b'0') as i64;
                frac_digits += 1;
            } else if frac_digits == 6 {
                round_up = c >= b'5';
                frac_digits += 1;
            }
            i += 1;
        }
    }
    if i == int_start || (i == int_start + 1 && s[int_start] == b'.' && !any_frac) {
        return None;
    }
    if matches!(s.get(i), Some(b'e' | b'E')) {
        // Rare exponent form: take the whole token through f64.
        let end = s[i..]
            .iter()
            .position(|c| c.is_ascii_whitespace())
            .map_or(s.len(), |p| i + p);
        let v: f64 = std::str::from_utf8(&s[..end]).ok()?.parse().ok()?;
        let us = (v * 1e6).round();
        if !us.is_finite() || us.abs() > crate::MAX_TIME_US as f64 {
            return None;
        }
        return Some((us as i64, end));
    }
    for _ in frac_digits.min(6)..6 {
        frac *= 10;
    }
    let mut us = int.checked_mul(1_000_000)?.checked_add(frac)?;
    if round_up {
        us += 1;
    }
    if us > crate::MAX_TIME_US {
        return None;
    }
    Some((if neg { -us } else { us }, i))
}

/// Parses a signed decimal integer; returns it and the bytes consumed.
#[inline]
pub(crate) fn parse_int(s: &[u8]) -> Option<(i64, usize)> {
    let mut i = 0;
    let neg = match s.first() {
        Some(b'-') => {
            i = 1;
            true
        }
        Some(b'+') => {
            i = 1;
            false
        }
        _ => false,
    };
    let start = i;
    let mut v: i64 = 0;
    while let Some(&c) = s.get(i) {
        if !c.is_ascii_digit() {
            break;
        }
        v = v.checked_mul(10)?.checked_add((c - b'0') as i64)?;
        i += 1;
    }
    if i == start {
        return None;
    }
    Some((if neg { -v } else { v }, i))
}

/// Number of leading spaces or tabs.
#[inline]
pub(crate) fn skip_blanks(s: &[u8]) -> usize {
    s.iter().take_while(|&&c| c == b' ' || c == b'\t').count()
}

/// Formats microseconds as decimal seconds with six decimals, exactly.
pub(crate) fn format_seconds(us: i64) -> String {
    let sign = if us < 0 { "-" } else { "" };
    let a = us.unsigned_abs();
    format!("{sign}{}.{:06}", a / 1_000_000, a % 1_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_are_exact_microseconds() {
        assert_eq!(parse_seconds_us(b"0.003653 215"), Some((3653, 8)));
        assert_eq!(
            parse_seconds_us(b"1506117890.123456"),
            Some((1_506_117_890_123_456, 17))
        );
        assert_eq!(parse_seconds_us(b"2"), Some((2_000_000, 1)));
        assert_eq!(parse_seconds_us(b"2."), Some((2_000_000, 2)));
        assert_eq!(parse_seconds_us(b".5"), Some((500_000, 2)));
        assert_eq!(parse_seconds_us(b"0.0000015"), Some((2, 9)));
        assert_eq!(parse_seconds_us(b"0.0000014999"), Some((1, 12)));
        assert_eq!(parse_seconds_us(b"-0.25"), Some((-250_000, 5)));
        assert_eq!(parse_seconds_us(b"1.5e-3 x"), Some((1500, 6)));
        assert_eq!(parse_seconds_us(b"abc"), None);
        assert_eq!(parse_seconds_us(b"."), None);
        assert_eq!(parse_seconds_us(b"1e999"), None);
        // Beyond 2^60 us, where a saturating conversion would make i64::MAX.
        for s in [
            "1e300",
            "1e13",
            "-1e13",
            "9223372036854.775807",
            "1152921504607",
            "nan",
        ] {
            assert_eq!(parse_seconds_us(s.as_bytes()), None, "{s}");
        }
        assert_eq!(
            parse_seconds_us(b"1152921504606.846976"),
            Some((crate::MAX_TIME_US, 20))
        );
    }

    #[test]
    fn format_round_trips() {
        for us in [
            0i64,
            1,
            999_999,
            1_000_000,
            -1,
            -1_500_000,
            1_506_117_890_123_456,
        ] {
            let s = format_seconds(us);
            assert_eq!(parse_seconds_us(s.as_bytes()).map(|v| v.0), Some(us), "{s}");
        }
    }

    #[test]
    fn ints() {
        assert_eq!(parse_int(b"345 "), Some((345, 3)));
        assert_eq!(parse_int(b"-1"), Some((-1, 2)));
        assert_eq!(parse_int(b"+1"), Some((1, 2)));
        assert_eq!(parse_int(b"x"), None);
        assert_eq!(parse_int(b"99999999999999999999"), None);
    }
}
