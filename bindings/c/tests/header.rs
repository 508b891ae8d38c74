//! The committed header is what cbindgen generates from the source: a changed
//! signature fails here until the header is regenerated.

#[test]
fn header_is_current() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(format!("{dir}/cbindgen.toml")).unwrap();
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(format!("{dir}/src/lib.rs"))
        .generate()
        .expect("cbindgen reads src/lib.rs")
        .write(&mut generated);
    let path = format!("{dir}/include/confluent.h");
    if std::env::var_os("CONFLUENT_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap();
        return;
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{path} is not what cbindgen generates from src/lib.rs: regenerate it with \
         `CONFLUENT_BLESS=1 cargo test -p confluent-c --test header` and commit it"
    );
}
