//! `config_parse`: `SorterConfig::from_toml` on arbitrary text (the scene config of
//! `guvsort serve --config`).
//!
//! Checked: never panics; an error names the origin; on `Ok` the config validates,
//! and serializing it back to TOML and parsing that again gives the same TOML
//! (compared as text, so NaN fields compare equal).
use guvsort::service::SorterConfig;

/// The whole check of one input.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match SorterConfig::from_toml(text, "fuzz.toml") {
        Err(e) => assert!(
            e.to_string().starts_with("fuzz.toml: "),
            "error does not name the origin: {e}"
        ),
        Ok(c) => {
            c.validate().expect("a parsed config validates");
            // Not every value has a TOML form (e.g. a NaN may print as `nan`, which
            // is valid TOML); a config that serializes must read back the same.
            if let Ok(t1) = toml::to_string(&c) {
                let c2 = SorterConfig::from_toml(&t1, "again.toml")
                    .unwrap_or_else(|e| panic!("serialized config does not parse: {e}\n{t1}"));
                let t2 = toml::to_string(&c2).expect("serializes again");
                assert_eq!(t1, t2, "TOML round trip changed the config");
            }
        }
    }
}
