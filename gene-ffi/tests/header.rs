//! Fails when regenerating `include/gene.h` with the pinned cbindgen would change it.
//! Re-mint after an intended API change: `GENE_BLESS=1 cargo test -p gene-ffi --test header`.

use std::path::PathBuf;

/// The header's version macros, from Cargo's version of gene-ffi.
fn version_defines() -> String {
    format!(
        "\n#define GENE_VERSION_MAJOR {}\n#define GENE_VERSION_MINOR {}\n#define GENE_VERSION_PATCH {}\n",
        env!("CARGO_PKG_VERSION_MAJOR"),
        env!("CARGO_PKG_VERSION_MINOR"),
        env!("CARGO_PKG_VERSION_PATCH"),
    )
}

fn committed_header() -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../include/gene.h");
    std::fs::read_to_string(path).unwrap_or_default()
}

#[test]
fn header_is_current() {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    config.after_includes = Some(version_defines());
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(&crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen failed")
        .write(&mut generated);
    let path = crate_dir.join("../include/gene.h");
    if std::env::var_os("GENE_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "include/gene.h is stale: run `GENE_BLESS=1 cargo test -p gene-ffi --test header` and commit it"
    );
}

/// The version macros C code compiles against match Cargo's version (the C tests check the
/// linked library's `gene_version()` against these macros).
#[test]
fn header_version_macros_match_cargo() {
    let header = committed_header();
    for (name, value) in [
        ("MAJOR", env!("CARGO_PKG_VERSION_MAJOR")),
        ("MINOR", env!("CARGO_PKG_VERSION_MINOR")),
        ("PATCH", env!("CARGO_PKG_VERSION_PATCH")),
    ] {
        let line = format!("#define GENE_VERSION_{name} {value}\n");
        assert!(
            header.contains(&line),
            "include/gene.h lacks `{}`",
            line.trim()
        );
    }
}
