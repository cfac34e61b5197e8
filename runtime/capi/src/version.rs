//! The library's version, so that firmware can check at start-up that the library it linked
//! is the one whose header it was compiled with (`sf_version() == SF_VERSION`).

/// Major version of this library and header (semantic versioning: a new major version may
/// change the ABI).
pub const SF_VERSION_MAJOR: u32 = 0;
/// Minor version (additions only).
pub const SF_VERSION_MINOR: u32 = 1;
/// Patch version (fixes only).
pub const SF_VERSION_PATCH: u32 = 0;
/// `SF_VERSION_MAJOR << 16 | SF_VERSION_MINOR << 8 | SF_VERSION_PATCH`: 0.1.0 is `0x000100`.
pub const SF_VERSION: u32 = 0x0000_0100;

/// The library's version, `SF_VERSION` of the header it was built with.
#[no_mangle]
pub extern "C" fn sf_version() -> u32 {
    SF_VERSION
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_version_is_the_crate_version() {
        let part = |s: &str| s.parse::<u32>().unwrap();
        assert_eq!(SF_VERSION_MAJOR, part(env!("CARGO_PKG_VERSION_MAJOR")));
        assert_eq!(SF_VERSION_MINOR, part(env!("CARGO_PKG_VERSION_MINOR")));
        assert_eq!(SF_VERSION_PATCH, part(env!("CARGO_PKG_VERSION_PATCH")));
        assert_eq!(
            SF_VERSION,
            SF_VERSION_MAJOR << 16 | SF_VERSION_MINOR << 8 | SF_VERSION_PATCH
        );
        assert_eq!(sf_version(), SF_VERSION);
    }
}
