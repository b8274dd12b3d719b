//! WGSL modules: helpers that several kernels share live in
//! `kernels/common/*.wgsl`, and a kernel pulls one in with a line
//!
//! ```text
//! //! include common/index.wgsl
//! ```
//!
//! The line is a WGSL comment, so an editor or naga reading the raw file sees
//! valid syntax; [`expand`] replaces it with the module's text when a pipeline
//! is built. Modules are embedded with `include_str!` (the binary reads no
//! files at run time) and listed once in [`MODULES`]. A module included twice,
//! directly or through another module, is emitted once; modules may include
//! other modules. WGSL declarations are order-free at module scope, so where a
//! module lands in the expanded source does not matter.

use std::borrow::Cow;
use std::collections::HashSet;

use super::error::{Error, Result};

/// The start of an include line (after leading whitespace); the rest of the
/// line is the module's path as listed in [`MODULES`].
pub const INCLUDE_DIRECTIVE: &str = "//! include ";

/// `(common/<name>, its embedded text)` for each file name in kernels/common.
macro_rules! modules {
    ($($name:literal),* $(,)?) => {
        &[$((
            concat!("common/", $name),
            include_str!(concat!("../../kernels/common/", $name)),
        )),*]
    };
}

/// Every shared module, by the path kernels name it with.
pub const MODULES: &[(&str, &str)] = modules![
    "activation.wgsl",
    "attention_backward_rows.wgsl",
    "attention_forward.wgsl",
    "attention_rows.wgsl",
    "conv3d_backward_params.wgsl",
    "conv3d_backward_rows.wgsl",
    "conv3d_params.wgsl",
    "index.wgsl",
    "layernorm_bindings.wgsl",
    "layernorm_row.wgsl",
    "mano.wgsl",
    "mano_blend.wgsl",
    "mano_chain.wgsl",
    "mano_keypoints.wgsl",
    "matmul_packed.wgsl",
    "matmul_strided.wgsl",
    "maxpool3d_params.wgsl",
    "reduce_bindings.wgsl",
    "reduction.wgsl",
    "reduction_subgroup.wgsl",
    "rng.wgsl",
    "rotation.wgsl",
    "softmax_bindings.wgsl",
    "softmax_row.wgsl",
    "vq_params.wgsl",
];

/// `source` with every include line replaced by its module (kernel name
/// `kernel` is for the error message). Sources without includes come back
/// borrowed.
pub fn expand<'a>(kernel: &str, source: &'a str) -> Result<Cow<'a, str>> {
    expand_with(kernel, source, MODULES)
}

/// [`expand`] against a given module table (the unit tests use their own).
pub fn expand_with<'a>(
    kernel: &str,
    source: &'a str,
    modules: &[(&str, &str)],
) -> Result<Cow<'a, str>> {
    if !source.lines().any(|l| include_target(l).is_some()) {
        return Ok(Cow::Borrowed(source));
    }
    let mut out = String::with_capacity(source.len() * 2);
    let mut seen = HashSet::new();
    splice(kernel, source, modules, &mut seen, &mut out)?;
    Ok(Cow::Owned(out))
}

/// The module path named by an include line, or None for any other line.
fn include_target(line: &str) -> Option<&str> {
    line.trim_start()
        .strip_prefix(INCLUDE_DIRECTIVE)
        .map(str::trim)
}

fn splice<'m>(
    kernel: &str,
    source: &str,
    modules: &[(&'m str, &'m str)],
    seen: &mut HashSet<&'m str>,
    out: &mut String,
) -> Result<()> {
    for line in source.lines() {
        let Some(target) = include_target(line) else {
            out.push_str(line);
            out.push('\n');
            continue;
        };
        let Some(&(name, text)) = modules.iter().find(|(name, _)| *name == target) else {
            let known: Vec<&str> = modules.iter().map(|(name, _)| *name).collect();
            return Err(Error::MissingInclude {
                kernel: kernel.to_string(),
                module: target.to_string(),
                known: known.join(", "),
            });
        };
        // Marked before splicing, so an include cycle ends instead of recursing.
        if seen.insert(name) {
            splice(kernel, text, modules, seen, out)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODS: &[(&str, &str)] = &[
        ("common/a.wgsl", "fn a() {}\n"),
        (
            "common/b.wgsl",
            "//! include common/a.wgsl\nfn b() { a(); }\n",
        ),
        (
            "common/self.wgsl",
            "//! include common/self.wgsl\nfn s() {}\n",
        ),
    ];

    #[test]
    fn source_without_includes_is_borrowed() {
        let src = "fn main() {}\n";
        assert!(matches!(
            expand_with("k", src, MODS).unwrap(),
            Cow::Borrowed(_)
        ));
    }

    #[test]
    fn include_is_replaced_by_the_module() {
        let out =
            expand_with("k", "//! include common/a.wgsl\nfn main() { a(); }\n", MODS).unwrap();
        assert_eq!(out, "fn a() {}\nfn main() { a(); }\n");
    }

    #[test]
    fn a_module_included_twice_is_emitted_once() {
        let src = "//! include common/a.wgsl\n  //! include common/a.wgsl  \nfn main() {}\n";
        let out = expand_with("k", src, MODS).unwrap();
        assert_eq!(out.matches("fn a()").count(), 1);
    }

    #[test]
    fn nested_includes_resolve_and_dedupe() {
        let src = "//! include common/b.wgsl\n//! include common/a.wgsl\nfn main() { b(); }\n";
        let out = expand_with("k", src, MODS).unwrap();
        assert_eq!(out, "fn a() {}\nfn b() { a(); }\nfn main() { b(); }\n");
    }

    #[test]
    fn a_module_including_itself_ends() {
        let out = expand_with("k", "//! include common/self.wgsl\n", MODS).unwrap();
        assert_eq!(out, "fn s() {}\n");
    }

    #[test]
    fn a_missing_module_names_the_kernel_and_the_module() {
        let err = expand_with("my_kernel", "//! include common/nope.wgsl\n", MODS).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("my_kernel") && msg.contains("common/nope.wgsl"),
            "{msg}"
        );
    }

    #[test]
    fn every_registered_module_expands() {
        for (name, text) in MODULES {
            expand(name, text).unwrap();
        }
    }
}
