//! Decimal digits without `core::fmt`: token values and tensor names need them, and the
//! formatting machinery would otherwise be linked into every firmware image.

/// Formats `v` in decimal into `buf`, returning the digits.
pub(crate) fn fmt_u32(v: u32, buf: &mut [u8; 10]) -> &str {
    let mut i = buf.len();
    let mut v = v;
    loop {
        i -= 1;
        if let Some(b) = buf.get_mut(i) {
            *b = b'0' + (v % 10) as u8;
        }
        v /= 10;
        if v == 0 || i == 0 {
            break;
        }
    }
    buf.get(i..)
        .and_then(|s| core::str::from_utf8(s).ok())
        .unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::fmt_u32;
    #[test]
    fn digits() {
        let mut b = [0u8; 10];
        assert_eq!(fmt_u32(0, &mut b), "0");
        assert_eq!(fmt_u32(17, &mut b), "17");
        assert_eq!(fmt_u32(4294967295, &mut b), "4294967295");
    }
}
