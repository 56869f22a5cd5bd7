//! Fails when regenerating `include/gene.h` with the pinned cbindgen would change it.
//! Re-mint after an intended API change: `GENE_BLESS=1 cargo test -p gene-ffi --test header`.

use std::path::PathBuf;

#[test]
fn header_is_current() {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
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
