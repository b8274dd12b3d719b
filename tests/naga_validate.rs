//! Parses and validates every WGSL file in `kernels/` with naga, so a shader
//! error shows up as a test failure naming the file and line, not as a GPU
//! error at run time.

use std::path::Path;

#[test]
fn every_kernel_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels");
    let mut checked = 0;
    let mut failures = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let source = std::fs::read_to_string(&path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        match naga::front::wgsl::parse_str(&source) {
            Err(e) => failures.push(format!(
                "{name}: parse error:\n{}",
                e.emit_to_string(&source)
            )),
            Ok(module) => {
                let mut validator = naga::valid::Validator::new(
                    naga::valid::ValidationFlags::all(),
                    naga::valid::Capabilities::all(),
                );
                if let Err(e) = validator.validate(&module) {
                    failures.push(format!(
                        "{name}: validation error:\n{}",
                        e.emit_to_string(&source)
                    ));
                }
            }
        }
        checked += 1;
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
    assert!(checked >= 1, "no kernels found in {}", dir.display());
}
