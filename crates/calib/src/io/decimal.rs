//! Decimal numbers read straight from bytes, correctly rounded by integer
//! arithmetic: the fast path of the recording reader. Every number ryu or
//! `printf` writes with up to 19 significant digits and a small exponent
//! takes it; anything else (more digits, `inf`, `nan`, large exponents)
//! is left to `str::parse::<f64>`, which gives the same value for every
//! string this accepts (the tests compare them on a million numbers).

/// 10^k for k in 0..=22 (10^22 < 2^74, so a quotient of a 128-bit
/// numerator keeps at least 54 bits).
const POW10: [u128; 23] = {
    let mut p = [1u128; 23];
    let mut k = 1;
    while k < 23 {
        p[k] = p[k - 1] * 10;
        k += 1;
    }
    p
};

/// ⌊2^(128 + s) / 10^k⌋ with s = ⌊log2 10^k⌋, so that it lies in
/// [2^127, 2^128): multiplying by it and shifting divides by 10^k to within
/// one (see [`divide_by_pow10`]). Long division at compile time.
const RECIPROCAL_POW10: [(u128, u32); 23] = {
    let mut table = [(0u128, 0u32); 23];
    let mut k = 1;
    while k < 23 {
        let d = POW10[k];
        let s = 127 - d.leading_zeros();
        // The dividend is a one followed by 128 + s zero bits.
        let (mut q, mut rem) = (0u128, 1u128);
        let mut bit = 0;
        while bit < 128 + s {
            rem <<= 1;
            q <<= 1;
            if rem >= d {
                rem -= d;
                q |= 1;
            }
            bit += 1;
        }
        table[k] = (q, s);
        k += 1;
    }
    table
};

/// ⌊(w · 2^64) / 10^k⌋ and its remainder, for 1 ≤ k ≤ 22 and w ≥ 2^63, by
/// multiplying with the reciprocal instead of a 128-bit division (which
/// costs a library call): the quotient so found is the true one or one
/// less, and one comparison of the remainder corrects it.
fn divide_by_pow10(w: u64, k: usize) -> (u128, u128) {
    debug_assert!(
        (1..POW10.len()).contains(&k),
        "10^{k} has no reciprocal entry"
    );
    let (reciprocal, s) = RECIPROCAL_POW10[k];
    let d = POW10[k];
    let (r_hi, r_lo) = ((reciprocal >> 64) as u64, reciprocal as u64);
    // ⌊w · 2^64 · R / 2^128⌋ = ⌊w · R / 2^64⌋ = w·R_hi + ⌊w·R_lo / 2^64⌋
    // (at most 2^128 − 2^64: no overflow).
    let high = u128::from(w) * u128::from(r_hi) + ((u128::from(w) * u128::from(r_lo)) >> 64);
    let mut q = high >> s;
    let numerator = u128::from(w) << 64;
    // q · d ≤ numerator < 2^128: the product does not wrap.
    let mut r = numerator - q * d;
    if r >= d {
        q += 1;
        r -= d;
    }
    (q, r)
}

/// 10^k as doubles (exact up to 10^22).
const POW10_F64: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// A number at the start of `b`: `[+-]digits[.digits][(e|E)[+-]digits]`
/// with at least one digit. Returns the value and the bytes it took, or
/// `None` when the text is not of that form or is outside the exact range
/// (then `str::parse` decides). Inlined into the reader's row loop, its
/// one caller: a call costs about a tenth of a number.
///
/// A number with at least 64 bytes of text from its start (every field
/// of a file but its last line's) is read by [`plain`] when it is a plain
/// decimal of at most 19 digits, as recorders write; anything else, and
/// the end of the text, by [`parse_general`]. Both give the same value
/// and length wherever `plain` answers (the tests read every number both
/// ways).
#[inline(always)]
pub(crate) fn parse_prefix(b: &[u8]) -> Option<(f64, usize)> {
    b.first_chunk::<WINDOW>()
        .and_then(plain)
        .or_else(|| parse_general(b))
}

/// Bytes [`plain`] may look at: a sign, 23 digits, a point and 23 more
/// digits, each run read eight bytes at a time, end within them.
const WINDOW: usize = 64;

/// `[+-]digits[.digits]` of at most 19 digits at the start of `b`, not
/// followed by an exponent or another point: each run of digits read in
/// at most three eight-byte steps that need no test for the text's end,
/// where [`parse_general`]'s loop tests for it and counts digits at
/// every step. `None` for anything else.
#[inline(always)]
fn plain(b: &[u8; WINDOW]) -> Option<(f64, usize)> {
    let negative = b[0] == b'-';
    let start = usize::from(negative || b[0] == b'+');
    let (mut mantissa, int_digits) = digit_run(b, start)?;
    let (mut i, mut exp10, mut count) = (start + int_digits, 0i32, int_digits);
    if b[i] == b'.' {
        let (frac, frac_digits) = digit_run(b, i + 1)?;
        if frac_digits > 0 {
            // Past 19 digits the product wraps; the count refuses it below.
            let scale = *POW10.get(frac_digits)? as u64;
            mantissa = mantissa.wrapping_mul(scale).wrapping_add(frac);
        }
        i += 1 + frac_digits;
        exp10 = -(frac_digits as i32);
        count += frac_digits;
    }
    if count == 0 || count > 19 || matches!(b[i], b'e' | b'E' | b'.') {
        return None;
    }
    Some((signed(negative, mantissa, exp10)?, i))
}

/// ±mantissa · 10^exp10 correctly rounded, a zero mantissa a signed zero
/// (`None` outside [`exact`]'s range).
#[inline(always)]
fn signed(negative: bool, mantissa: u64, exp10: i32) -> Option<f64> {
    let magnitude = if mantissa == 0 {
        0.0
    } else {
        exact(mantissa, exp10)?
    };
    Some(if negative { -magnitude } else { magnitude })
}

/// The digits of `b` from `i` on, up to 23 of them: their value (wrapping
/// past 19 digits: [`plain`] refuses those) and their number. `None` for
/// 24 or more.
#[inline(always)]
fn digit_run(b: &[u8; WINDOW], i: usize) -> Option<(u64, usize)> {
    let mut value = 0u64;
    for step in 0..3 {
        let (low, non_digits) = digit_word(b, i + 8 * step);
        if non_digits != 0 {
            let n = (non_digits.trailing_zeros() / 8) as usize;
            return Some((append_digits(value, low, n), 8 * step + n));
        }
        value = append_digits(value, low, 8);
    }
    None
}

/// The eight bytes of `b` from `i`, less `'0'` each (a digit's value where
/// it is a digit), and the top bit of every byte that is not a digit.
#[inline(always)]
fn digit_word(b: &[u8; WINDOW], i: usize) -> (u64, u64) {
    digit_bytes(u64::from_le_bytes(
        b[i..i + 8].try_into().expect("eight bytes"),
    ))
}

/// Eight bytes `v` less `'0'` each, and the top bit of every byte that is
/// not a digit: a byte is a digit when b - '0' does not borrow and b + 0x46
/// does not carry into its top bit (the SWAR test of fast_float).
#[inline(always)]
fn digit_bytes(v: u64) -> (u64, u64) {
    let low = v.wrapping_sub(0x3030_3030_3030_3030);
    let non_digits = (v.wrapping_add(0x4646_4646_4646_4646) | low) & 0x8080_8080_8080_8080;
    (low, non_digits)
}

/// [`parse_prefix`] for any text: the digits read in a loop that stops at
/// the text's end, an exponent, and leading zeros that do not count
/// towards the 19 digits.
#[inline(always)]
fn parse_general(b: &[u8]) -> Option<(f64, usize)> {
    let mut i = 0;
    let negative = match b.first() {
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
    let mut mantissa: u64 = 0;
    let mut exp10: i32 = 0;
    let int_start = i;
    i = digits(b, i, &mut mantissa);
    let mut digit_count = i - int_start;
    if b.get(i) == Some(&b'.') {
        i += 1;
        let frac_start = i;
        i = digits(b, i, &mut mantissa);
        exp10 -= (i - frac_start) as i32;
        digit_count += i - frac_start;
    }
    if digit_count == 0 {
        return None;
    }
    // More than 19 significant digits may have wrapped the u64 (leading
    // zeros do not count: they left the mantissa at zero).
    if digit_count > 19 {
        let leading_zeros = b[int_start..i]
            .iter()
            .take_while(|&&c| c == b'0' || c == b'.')
            .filter(|&&c| c == b'0')
            .count();
        if digit_count - leading_zeros > 19 {
            return None;
        }
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        i += 1;
        let exp_negative = match b.get(i) {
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
        let (mut exp, start) = (0i32, i);
        while let Some(d) = b.get(i).map(|c| c.wrapping_sub(b'0')).filter(|&d| d <= 9) {
            if i - start >= 4 {
                return None;
            }
            exp = exp * 10 + i32::from(d);
            i += 1;
        }
        if i == start {
            return None;
        }
        exp10 += if exp_negative { -exp } else { exp };
    }
    Some((signed(negative, mantissa, exp10)?, i))
}

/// Reads the decimal digits of `b` from `i` into `mantissa` (wrapping: the
/// caller counts them), eight at a time where it can; returns where they
/// end. Inlined: it runs twice per number, and a call costs about a
/// fifth of what it does.
#[inline(always)]
fn digits(b: &[u8], mut i: usize, mantissa: &mut u64) -> usize {
    while let Some(chunk) = b.get(i..i + 8) {
        let (low, non_digits) =
            digit_bytes(u64::from_le_bytes(chunk.try_into().expect("eight bytes")));
        if non_digits == 0 {
            *mantissa = append_digits(*mantissa, low, 8);
            i += 8;
            continue;
        }
        let n = (non_digits.trailing_zeros() / 8) as usize;
        *mantissa = append_digits(*mantissa, low, n);
        return i + n;
    }
    // The last seven bytes of the buffer, one at a time.
    while let Some(d) = b.get(i).map(|c| c.wrapping_sub(b'0')).filter(|&d| d <= 9) {
        *mantissa = mantissa.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    i
}

/// `value` followed by the first `n` (at most 8) digits of a word of digit
/// values (`low` of [`digit_bytes`]), wrapping. Fewer than eight take the
/// same conversion, shifted to the top of the word: the bytes before the
/// first non-digit are exact (borrows and carries move only towards later
/// bytes, and the ones before it are all digits).
#[inline(always)]
fn append_digits(value: u64, low: u64, n: usize) -> u64 {
    if n == 0 {
        return value;
    }
    value
        .wrapping_mul(POW10[n] as u64)
        .wrapping_add(eight_digits(low << (8 * (8 - n))))
}

/// The number eight digit values (one per byte, the first in the lowest
/// byte) make: pairs, then quads, then all eight, by multiply-and-shift.
#[inline(always)]
fn eight_digits(low: u64) -> u64 {
    let pairs = low.wrapping_mul(10).wrapping_add(low >> 8);
    ((pairs & 0x0000_00ff_0000_00ff)
        .wrapping_mul(100 + (1_000_000 << 32))
        .wrapping_add(((pairs >> 16) & 0x0000_00ff_0000_00ff).wrapping_mul(1 + (10_000 << 32))))
        >> 32
}

/// mantissa · 10^exp10, correctly rounded (half to even), when
/// 10^|exp10| ≤ 10^22 (or 10^19 for a positive exponent).
#[inline(always)]
fn exact(mantissa: u64, exp10: i32) -> Option<f64> {
    if exp10 >= 0 {
        // The product fits: 10^19 < 2^64.
        let p = *POW10.get(exp10 as usize).filter(|_| exp10 <= 19)?;
        return round(u128::from(mantissa) * p, false, 0);
    }
    let k = (-exp10) as usize;
    if k >= POW10.len() {
        return None;
    }
    if mantissa < 1 << 53 {
        // Both exact as doubles: one correctly rounded division (Clinger's
        // fast path).
        return Some(mantissa as f64 / POW10_F64[k]);
    }
    // Numerator mantissa · 2^(64 + lz), its top bit at 127: the quotient
    // has at least 54 bits (the divisor has at most 74), the remainder
    // says whether any is left.
    let lz = mantissa.leading_zeros();
    let (q, r) = divide_by_pow10(mantissa << lz, k);
    round(q, r != 0, -((lz + 64) as i32))
}

/// (m + a fraction that is non-zero when `sticky`) · 2^exp2 to the nearest
/// double, ties to even; `None` outside the normal range (and in its top
/// binade, where rounding up would carry into the pattern of infinity), or
/// when m has at most 53 bits and a fraction (which can then not be rounded
/// without its value). m > 0.
#[inline(always)]
fn round(m: u128, sticky: bool, exp2: i32) -> Option<f64> {
    debug_assert!(m != 0, "a zero mantissa is handled by the caller");
    // m with its leading one at bit 127: the top 64 bits hold the 53 kept,
    // the first dropped and ten more; any bit below them only sets sticky.
    let lz = m.leading_zeros();
    if lz >= 128 - 53 && sticky {
        return None;
    }
    let normalised = m << lz;
    let top = (normalised >> 64) as u64;
    let sticky = sticky || normalised as u64 != 0;
    let kept = top >> 11;
    let dropped = top & 0x7ff;
    let up = dropped > 0x400 || (dropped == 0x400 && (sticky || kept & 1 == 1));
    // The value is about kept · 2^(exp2 + 75 − lz), kept's leading one at
    // bit 52: its biased exponent follows. Adding the rounding increment to
    // the bit pattern carries a mantissa of 2^53 into the exponent, as
    // rounding up to the next binade must.
    let biased = exp2 + 75 - lz as i32 + 52 + 1023;
    if !(1..=2045).contains(&biased) {
        return None;
    }
    Some(f64::from_bits(
        ((biased as u64 - 1) << 52) + kept + u64::from(up),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// `s` read as a whole: alone (the end of a text, [`parse_general`])
    /// and followed by a line break and more text (a whole window, so
    /// [`plain`] where it answers), which must agree to the bit.
    fn parse(s: &str) -> Option<f64> {
        let whole = |b: &[u8]| {
            parse_prefix(b)
                .filter(|&(_, n)| n == s.len())
                .map(|(x, _)| x.to_bits())
        };
        let alone = whole(s.as_bytes());
        let followed = whole(format!("{s}\n{}", "7".repeat(WINDOW)).as_bytes());
        assert_eq!(alone, followed, "{s}: read alone and followed by more text");
        alone.map(f64::from_bits)
    }

    /// Where the fast path gives a value it is the one `str::parse` gives,
    /// bit for bit, including halfway cases and signed zeros.
    fn agrees(s: &str) {
        if let Some(x) = parse(s) {
            let y: f64 = s.parse().unwrap_or_else(|_| panic!("{s}: std refuses it"));
            assert_eq!(x.to_bits(), y.to_bits(), "{s}: {x:e} vs {y:e}");
        }
    }

    #[test]
    fn halfway_and_edge_cases_round_as_std_does() {
        for s in [
            "0",
            "-0",
            "-0.0",
            "+1",
            "1.",
            ".5",
            "0.1",
            "0.3",
            "1e-22",
            "1e22",
            "1e19",
            "9007199254740992",
            "9007199254740993",
            "9007199254740995",
            "9007199254740994.5",
            "18446744073709551615",
            "1844674407370955161.5",
            "0.000000000000000000001",
            "1700000000.9724767",
            "3.2484374999999996",
            "-60.00000000000001",
            "2.2250738585072014e-308",
            "1.7976931348623157e308",
            "4.9e-324",
            "123.456e-3",
            "5e-1",
            "1E+2",
            "0.000123",
            "1234567890123456789",
            // Rounding up into the next binade (a mantissa of 2^53 carries
            // into the exponent): by division, by a tie to even, and from an
            // integer of 54 bits.
            "0.99999999999999999",
            "1.9999999999999999",
            "9007199254740991.5",
            "18014398509481983",
        ] {
            agrees(s);
        }
        for s in ["", "-", ".", "e5", "1e", "1e+", "inf", "nan", "1x"] {
            assert!(parse(s).is_none(), "{s}");
        }
        // The common cases do take the fast path.
        for s in [
            "1700000000.9724767",
            "3.2484374999999996",
            "-0.04",
            "1e-3",
            "0.1",
            "0.99999999999999999",
            "1.9999999999999999",
            "9007199254740991.5",
            "18014398509481983",
        ] {
            assert!(parse(s).is_some(), "{s}");
        }
    }

    /// Numbers as recorders write them (shortest forms of times, angles,
    /// fields; a sign, a point at either end) are read by [`plain`] itself,
    /// not left to the general reader, and what it refuses is refused.
    #[test]
    fn recorder_numbers_take_the_plain_path() {
        let window = |s: &str| {
            let text = format!("{s},{}", "1".repeat(WINDOW));
            *text.as_bytes().first_chunk::<WINDOW>().expect("a window")
        };
        for s in [
            "1700000000.9724767",
            "-10.733333333333334",
            "3.2484374999999996",
            "-0.909090909090909",
            "-90.0",
            "-0.0",
            "5",
            "+5",
            ".5",
            "5.",
            "9999999999999999999",
            "0.000000000000000001",
        ] {
            let (x, n) = plain(&window(s)).unwrap_or_else(|| panic!("{s}: not read by plain"));
            assert_eq!(n, s.len(), "{s}");
            assert_eq!(x.to_bits(), s.parse::<f64>().unwrap().to_bits(), "{s}");
        }
        for s in [
            "1e5",
            "1.5e3",
            "1.2.3",
            "12345678901234567890",
            "0.000000000000000000012",
            "123456789012345678901234",
            "-",
            ".",
            "",
        ] {
            assert_eq!(plain(&window(s)), None, "{s}");
        }
    }

    #[test]
    fn division_by_the_reciprocal_is_the_128_bit_division() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for k in 1..23 {
            let d = POW10[k];
            let check = |w: u64| {
                let n = u128::from(w) << 64;
                assert_eq!(divide_by_pow10(w, k), (n / d, n % d), "w = {w}, k = {k}");
            };
            check(1 << 63);
            check(u64::MAX);
            // Exact quotients (w · 2^64 is a multiple of 10^k when 5^k
            // divides w) and their neighbours.
            let five = (d >> k) as u64;
            for j in 1..4 {
                let w = five * ((1 << 63) / five + j);
                for w in [w - 1, w, w + 1] {
                    check(w);
                }
            }
            for _ in 0..20_000 {
                check(rng.gen::<u64>() | 1 << 63);
            }
        }
    }

    #[test]
    fn a_million_numbers_read_as_std_reads_them() {
        // A fixed seed: the test is the same on every run.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut next = move || rng.gen::<u64>();
        let mut ryu = ryu::Buffer::new();
        let mut fast = 0;
        for k in 0..1_000_000u32 {
            let r = next();
            let x = match k % 4 {
                // Any finite double.
                0 => f64::from_bits(r),
                // Recording-like magnitudes: times, angles, millimetres.
                1 => (r >> 11) as f64 / (1u64 << 53) as f64 * 10f64.powi((r % 24) as i32 - 12),
                2 => 1.7e9 + (r >> 11) as f64 / (1u64 << 53) as f64 * 3600.0,
                _ => ((r >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 360.0,
            };
            if !x.is_finite() {
                continue;
            }
            let shortest = ryu.format(x).to_string();
            let fixed = format!("{x:.6}");
            let digits = format!("{}e{}", r % 100_000_000_000, (r >> 40) as i32 % 40 - 20);
            // 18 and 19 significant digits with a negative exponent: the
            // 128-bit quotient's path.
            let long = format!("{}e-{}", r >> (1 + r % 8), r % 23);
            for s in [&shortest, &fixed, &digits, &long] {
                agrees(s);
                fast += usize::from(parse(s).is_some());
            }
        }
        // Most of them are in the exact range.
        assert!(fast > 3_000_000, "{fast}");
    }
}
