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

/// Every entry point binds no more storage buffers than
/// `REQUIRED_LIMITS` promises a host (what `Context::from_device` checks),
/// and its fixed workgroup size and workgroup memory fit those limits too.
#[test]
fn every_entry_point_fits_the_required_limits() {
    let limits = latentact::runtime::REQUIRED_LIMITS;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels");
    let (mut most, mut failures) = ((0, String::new()), Vec::new());
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let raw = std::fs::read_to_string(&path).unwrap();
        let source = wgsl::expand(&name, &raw).unwrap().into_owned();
        let module = naga::front::wgsl::parse_str(&source).unwrap();
        let info = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap();
        for (i, ep) in module.entry_points.iter().enumerate() {
            let uses = info.get_entry_point(i);
            let (mut storage, mut shared) = (0u32, 0u32);
            for (h, var) in module.global_variables.iter() {
                if uses[h].is_empty() {
                    continue;
                }
                match var.space {
                    naga::AddressSpace::Storage { .. } => storage += 1,
                    // Override-sized arrays (WG-long trees, attention's tile
                    // that its launcher sizes by the device limit) are sized
                    // at pipeline creation; only the fixed ones count here.
                    naga::AddressSpace::WorkGroup => {
                        let inner = &module.types[var.ty].inner;
                        if !matches!(
                            inner,
                            naga::TypeInner::Array {
                                size: naga::ArraySize::Pending(_),
                                ..
                            }
                        ) {
                            shared += inner.size(module.to_ctx());
                        }
                    }
                    _ => {}
                }
            }
            let what = format!("{name} {}", ep.name);
            if storage > most.0 {
                most = (storage, what.clone());
            }
            if storage > limits.max_storage_buffers_per_shader_stage {
                failures.push(format!("{what}: {storage} storage buffers"));
            }
            if shared > limits.max_compute_workgroup_storage_size {
                failures.push(format!("{what}: {shared} bytes of workgroup memory"));
            }
            let [x, y, z] = ep.workgroup_size;
            if x * y * z > limits.max_compute_invocations_per_workgroup {
                failures.push(format!("{what}: workgroup of {x}x{y}x{z}"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // Not more than needed either: a host should not have to ask for more.
    assert_eq!(
        most.0, limits.max_storage_buffers_per_shader_stage,
        "REQUIRED_LIMITS asks for more storage buffers than the largest kernel ({}) binds",
        most.1
    );
}

/// Every function-scope `var` has an initializer. WGSL zeroes a `var` each
/// time its declaration runs, but Chromium's compiler (measured on
/// SwiftShader, web/browser_test.py) zeroed `skin_blocked`'s accumulators,
/// declared inside a loop, only on the first pass: every batch item after
/// the first of a block got the earlier ones' transforms added in. An
/// explicit `= T()` is zeroed on every pass everywhere.
#[test]
fn function_scope_vars_are_initialised() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels");
    let mut bare = Vec::new();
    for sub in [dir.clone(), dir.join("common")] {
        for entry in std::fs::read_dir(&sub).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            for (i, line) in text.lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                // Module-scope declarations start at column 0 (var<private>,
                // var<workgroup>, resources); function-scope ones are indented.
                let indented = code.starts_with(char::is_whitespace);
                let decl = code.trim_start();
                if indented && decl.starts_with("var ") && !decl.contains('=') {
                    bare.push(format!("{}:{}: {}", path.display(), i + 1, decl.trim()));
                }
            }
        }
    }
    assert!(
        bare.is_empty(),
        "function-scope vars without an initializer (write `= T()`):\n{}",
        bare.join("\n")
    );
}
