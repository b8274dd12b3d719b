//! Parses and validates every WGSL file in `kernels/` with naga, so a shader
//! error shows up as a test failure naming the file and line, not as a GPU
//! error at run time. Each kernel is validated as the runtime compiles it:
//! with its `//! include common/...` lines expanded.

use std::path::Path;

use latentact::runtime::wgsl;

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
        let raw = std::fs::read_to_string(&path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let source = match wgsl::expand(&name, &raw) {
            Ok(s) => s.into_owned(),
            Err(e) => {
                failures.push(format!("{name}: {e}"));
                continue;
            }
        };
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

/// The embedded registry and `kernels/common/` list the same modules, so a new
/// module file cannot be forgotten in the registry (or a stale entry linger).
#[test]
fn the_module_registry_matches_kernels_common() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels/common");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| format!("common/{}", e.unwrap().file_name().to_string_lossy()))
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    let mut registered: Vec<String> = wgsl::MODULES.iter().map(|(n, _)| n.to_string()).collect();
    registered.sort();
    assert_eq!(registered, on_disk);
    for (name, text) in wgsl::MODULES {
        let file = std::fs::read_to_string(dir.join(name.trim_start_matches("common/"))).unwrap();
        assert_eq!(*text, file, "{name}: embedded text differs from the file");
    }
}
