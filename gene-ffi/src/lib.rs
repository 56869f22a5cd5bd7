//! # gene-ffi
//!
//! The C ABI of gene (see `include/gene.h`). The full API arrives with the FFI issue; today it
//! exports the library version so C code can check what it linked.
#![deny(missing_docs)]

/// The library version as a NUL-terminated string, e.g. `"0.1.0"`. Never NULL; static storage.
#[unsafe(no_mangle)]
pub extern "C" fn gene_version() -> *const core::ffi::c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

#[cfg(test)]
mod tests {
    #[test]
    fn version_matches_cargo() {
        // SAFETY: gene_version returns a pointer to a static NUL-terminated string.
        let v = unsafe { core::ffi::CStr::from_ptr(super::gene_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }
}
