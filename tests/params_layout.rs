//! Ties every kernel's Rust parameter struct to its WGSL twin: for each
//! WGSL file in `kernels/` (expanded as the runtime compiles it) and each
//! entry point that binds a uniform at group 0 binding 0, the kernel
//! registered for that (file, entry) must carry a `Params` struct with the
//! WGSL struct's name, span, and members (names, offsets and sizes, in
//! order). An entry point binding a uniform with no registered twin fails,
//! and so does a registration that names no entry point, binds parameters
//! where the WGSL has none, or holds another text than the file.

use std::collections::HashMap;
use std::path::Path;

use latentact::runtime::params::Layout;
use latentact::runtime::{wgsl, KernelInfo};

/// The uniform at group 0 binding 0 that entry point `index` uses, as
/// (variable name, struct name, members (name, offset, size), span).
type Uniform = (String, String, Vec<(String, u32, u32)>, u32);

fn uniform_of(
    module: &naga::Module,
    info: &naga::valid::ModuleInfo,
    index: usize,
) -> Result<Option<Uniform>, String> {
    let uses = info.get_entry_point(index);
    for (h, var) in module.global_variables.iter() {
        let at_0_0 = matches!(&var.binding, Some(b) if b.group == 0 && b.binding == 0);
        if !at_0_0 || uses[h].is_empty() || var.space != naga::AddressSpace::Uniform {
            continue;
        }
        let ty = &module.types[var.ty];
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            return Err(format!(
                "uniform {:?} is not a struct",
                var.name.as_deref().unwrap_or("?")
            ));
        };
        let members = members
            .iter()
            .map(|m| {
                (
                    m.name.clone().unwrap_or_default(),
                    m.offset,
                    module.types[m.ty].inner.size(module.to_ctx()),
                )
            })
            .collect();
        return Ok(Some((
            var.name.clone().unwrap_or_default(),
            ty.name.clone().unwrap_or_default(),
            members,
            *span,
        )));
    }
    Ok(None)
}

/// Every way `rust` differs from the WGSL uniform `wgsl`.
fn compare(what: &str, rust: &Layout, wgsl: &Uniform) -> Vec<String> {
    let (_, name, members, span) = wgsl;
    let mut out = Vec::new();
    let head = format!("{what}: Rust {} vs WGSL struct {name}", rust.rust_name);
    if rust.wgsl_name != name {
        out.push(format!(
            "{head}: registered as the twin of WGSL struct {}",
            rust.wgsl_name
        ));
    }
    if rust.size != *span {
        out.push(format!(
            "{head}: size {} bytes, WGSL span {span}",
            rust.size
        ));
    }
    for i in 0..rust.fields.len().max(members.len()) {
        match (rust.fields.get(i), members.get(i)) {
            (Some(f), Some((m, offset, size))) => {
                if f.name != m || f.offset != *offset || f.size != *size {
                    out.push(format!(
                        "{head}: member {i} is {}@{}+{} in Rust, {m}@{offset}+{size} in WGSL \
                         (name@offset+size)",
                        f.name, f.offset, f.size
                    ));
                }
            }
            (Some(f), None) => out.push(format!(
                "{head}: Rust member {} has no WGSL counterpart",
                f.name
            )),
            (None, Some((m, _, _))) => {
                out.push(format!("{head}: WGSL member {m} is missing in Rust"))
            }
            (None, None) => unreachable!(),
        }
    }
    out
}

#[test]
fn every_uniform_has_a_matching_rust_twin() {
    let registered = latentact::kernels::registered();
    let mut by_entry: HashMap<(&str, &str), Vec<&KernelInfo>> = HashMap::new();
    for k in &registered {
        by_entry
            .entry((k.source.name, k.entry))
            .or_default()
            .push(k);
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels");
    let mut failures = Vec::new();
    let mut seen = HashMap::new();
    let (mut uniforms, mut files) = (0, 0);
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        files += 1;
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
            let what = format!("{name} {}", ep.name);
            let regs = by_entry
                .get(&(name.as_str(), ep.name.as_str()))
                .cloned()
                .unwrap_or_default();
            seen.insert((name.clone(), ep.name.clone()), ());
            for k in &regs {
                if k.source.text != raw {
                    failures.push(format!(
                        "{what}: the registered source text differs from the file"
                    ));
                }
            }
            let uniform = match uniform_of(&module, &info, i) {
                Ok(u) => u,
                Err(e) => {
                    failures.push(format!("{what}: {e}"));
                    continue;
                }
            };
            match uniform {
                Some(u) => {
                    uniforms += 1;
                    if regs.is_empty() {
                        failures.push(format!(
                            "{what}: binds uniform {} of WGSL struct {} but no kernel with a \
                             Rust twin is registered (latentact::kernels::registered)",
                            u.0, u.1
                        ));
                    }
                    for k in &regs {
                        failures.extend(compare(&what, k.params, &u));
                    }
                }
                None => {
                    for k in regs.iter().filter(|k| k.params.size != 0) {
                        failures.push(format!(
                            "{what}: binds no uniform, but is registered with parameters {}",
                            k.params.rust_name
                        ));
                    }
                }
            }
        }
    }
    for k in &registered {
        if !seen.contains_key(&(k.source.name.to_string(), k.entry.to_string())) {
            failures.push(format!(
                "registered kernel {} {} names no entry point in kernels/",
                k.source.name, k.entry
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        files > 30 && uniforms > 50,
        "{files} files, {uniforms} uniforms"
    );
}
