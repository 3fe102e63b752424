//! Every scenario in launch/ parses and validates, and sets up.

use decswarm_core::scenario::Scenario;

#[test]
fn every_launch_file_parses() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "toml") {
            let text = std::fs::read_to_string(&p).unwrap();
            let sc = Scenario::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            sc.setup().unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(format!("{}.toml", sc.name), p.file_name().unwrap().to_string_lossy(), "name matches file");
            n += 1;
        }
    }
    assert!(n >= 12, "{n} launch files");
}
