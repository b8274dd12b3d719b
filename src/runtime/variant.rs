//! Kernel variants: one op family (matmul, softmax, conv3d, ...) computed by
//! one of several kernels named by their algorithm. Every family's choice
//! goes through [`Family::choose`]: a variant the caller names (`*_with`
//! launchers, `kernel run variant=`), else the one the user forced for the
//! whole context ([`ContextOptions::variants`](super::ContextOptions::variants),
//! the CLI's `LATENTACT_VARIANT=matmul=tiled` and `bench --variant`), else
//! the family's own automatic pick for the adapter and shape. A forced
//! variant the adapter cannot run is an error, never a silent fallback; one
//! that cannot compute a given shape (a row kernel on a strided axis, a vec4
//! kernel on widths not a multiple of 4) leaves that shape to the automatic
//! pick, so a whole model runs with it, and bench lines record every variant
//! that ran ([`Context::record_variants`]).

use std::collections::BTreeMap;
use std::fmt;
use std::marker::PhantomData;

use super::context::Context;
use super::error::{Error, Result};

/// The variants of a kernel family, each named by its algorithm. Implemented
/// by every variant enum; the family it belongs to is a [`Family`] constant
/// (the row-wise kernels of reduce, softmax and layernorm share one enum).
pub trait KernelVariant: Copy + Eq + fmt::Debug + Send + Sync + 'static {
    /// Every variant, in a fixed order.
    fn all() -> &'static [Self];
    /// The name `LATENTACT_VARIANT`, `bench --variant` and bench lines use:
    /// the algorithm, as in the kernel file's name (`tiled`, `subgroup`).
    fn name(self) -> &'static str;
    /// Whether this adapter can run the variant at all (shape limits are
    /// the launcher's to check).
    fn is_supported(self, ctx: &Context) -> bool;
    /// The variant of `name`, if there is one.
    fn parse(name: &str) -> Option<Self> {
        Self::all().iter().copied().find(|v| v.name() == name)
    }
}

/// One family of kernels choosing among the variants `V`; the family's name
/// is what an override names (`matmul` in `matmul=tiled`).
pub struct Family<V> {
    /// `matmul`, `softmax`, `conv3d_backward_dx`, ...
    pub name: &'static str,
    variants: PhantomData<fn() -> V>,
}

impl<V: KernelVariant> Family<V> {
    /// The family `name`.
    pub const fn new(name: &'static str) -> Self {
        Family {
            name,
            variants: PhantomData,
        }
    }

    /// The family without its variant type, for the registry the override
    /// parser and the context check read.
    pub const fn info(&self) -> FamilyInfo {
        FamilyInfo {
            name: self.name,
            names: names::<V>,
            supported: supported::<V>,
        }
    }

    /// The variant the context's options force for this family, if any.
    pub fn forced(&self, ctx: &Context) -> Option<V> {
        ctx.variant_overrides().get(self.name).and_then(V::parse)
    }

    /// `explicit` if given, else the context's forced variant where `fits`
    /// says the problem's shape admits it, else `auto()`. A forced variant
    /// this adapter cannot run is an error naming `op`; an explicit one is
    /// the launcher's to check, with its own messages. The choice is
    /// recorded for bench lines ([`Context::record_variants`]).
    pub fn choose(
        &self,
        ctx: &Context,
        op: &str,
        explicit: Option<V>,
        fits: impl Fn(V) -> bool,
        auto: impl FnOnce() -> V,
    ) -> Result<V> {
        let v = self.pick(ctx, op, explicit, fits, auto)?;
        self.ran(ctx, v);
        Ok(v)
    }

    /// [`Family::choose`] without recording, for a launcher that may still
    /// change its mind (it calls [`Family::ran`] with what it runs).
    pub fn pick(
        &self,
        ctx: &Context,
        op: &str,
        explicit: Option<V>,
        fits: impl Fn(V) -> bool,
        auto: impl FnOnce() -> V,
    ) -> Result<V> {
        let v = match (explicit, self.forced(ctx)) {
            (Some(v), _) => return Ok(v),
            (None, Some(v)) => v,
            (None, None) => return Ok(auto()),
        };
        if !v.is_supported(ctx) {
            return Err(Error::Variant(format!(
                "{op}: {} variant {} (forced by the variant override) is not supported on \
                 adapter {}; supported: {}",
                self.name,
                v.name(),
                ctx.adapter_name(),
                supported_names::<V>(ctx).join(", ")
            )));
        }
        // A shape the forced kernel cannot compute (a strided axis for a
        // row kernel, widths not a multiple of 4 for a vec4 one) runs the
        // automatic pick; bench lines list both.
        Ok(if fits(v) { v } else { auto() })
    }

    /// The variants a bench runs one case each for: the forced one, or else
    /// every one this adapter supports.
    pub fn bench_variants(&self, ctx: &Context) -> Vec<V> {
        match self.forced(ctx) {
            Some(v) => vec![v],
            None => V::all()
                .iter()
                .copied()
                .filter(|v| v.is_supported(ctx))
                .collect(),
        }
    }

    /// Records that this family ran `v` (for bench lines).
    pub fn ran(&self, ctx: &Context, v: V) {
        ctx.note_variant(self.name, v.name());
    }
}

fn names<V: KernelVariant>() -> Vec<&'static str> {
    V::all().iter().map(|v| v.name()).collect()
}

fn supported<V: KernelVariant>(name: &str, ctx: &Context) -> Option<bool> {
    V::parse(name).map(|v| v.is_supported(ctx))
}

fn supported_names<V: KernelVariant>(ctx: &Context) -> Vec<&'static str> {
    V::all()
        .iter()
        .filter(|v| v.is_supported(ctx))
        .map(|v| v.name())
        .collect()
}

/// A registered family: its name, its variants' names and their adapter
/// support, without the variant type.
#[derive(Clone, Copy)]
pub struct FamilyInfo {
    /// The family's name.
    pub name: &'static str,
    /// Its variants' names.
    pub names: fn() -> Vec<&'static str>,
    /// Whether the named variant runs on this adapter (None: no such variant).
    pub supported: fn(&str, &Context) -> Option<bool>,
}

impl fmt::Debug for FamilyInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}={}", self.name, (self.names)().join("|"))
    }
}

/// Variants forced per family, as `matmul=tiled,softmax=rows` says; checked
/// against the registered families (`crate::kernels::variant_families`) when
/// parsed and against the adapter when a context is built with them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct VariantOverrides(BTreeMap<&'static str, &'static str>);

impl VariantOverrides {
    /// None forced: every family picks for itself.
    pub fn none() -> VariantOverrides {
        VariantOverrides::default()
    }

    /// `family=variant` pairs separated by commas (whitespace around them is
    /// ignored; an empty spec forces nothing). An unknown family or variant,
    /// a pair without `=` or a family named twice is an error naming the
    /// known ones.
    pub fn parse(spec: &str) -> Result<VariantOverrides> {
        Self::parse_with(spec, &crate::kernels::variant_families())
    }

    fn parse_with(spec: &str, families: &[FamilyInfo]) -> Result<VariantOverrides> {
        let known = || {
            families
                .iter()
                .map(|f| format!("{f:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut out = BTreeMap::new();
        for pair in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let Some((family, variant)) = pair.split_once('=') else {
                return Err(Error::Variant(format!(
                    "{pair:?} is not family=variant (known: {})",
                    known()
                )));
            };
            let (family, variant) = (family.trim(), variant.trim());
            let Some(info) = families.iter().find(|f| f.name == family) else {
                return Err(Error::Variant(format!(
                    "unknown kernel family {family:?} (known: {})",
                    known()
                )));
            };
            let names = (info.names)();
            let Some(&name) = names.iter().find(|n| **n == variant) else {
                return Err(Error::Variant(format!(
                    "unknown {family} variant {variant:?} (known: {})",
                    names.join(", ")
                )));
            };
            if out.insert(info.name, name).is_some() {
                return Err(Error::Variant(format!("family {family} is named twice")));
            }
        }
        Ok(VariantOverrides(out))
    }

    /// The variant forced for `family`.
    pub fn get(&self, family: &str) -> Option<&'static str> {
        self.0.get(family).copied()
    }

    /// Whether nothing is forced.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// (family, variant) pairs, by family.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &'static str)> + '_ {
        self.0.iter().map(|(f, v)| (*f, *v))
    }

    /// Errors unless `ctx`'s adapter can run every forced variant.
    pub(crate) fn check(&self, ctx: &Context) -> Result<()> {
        let families = crate::kernels::variant_families();
        for (family, name) in self.iter() {
            let info = families.iter().find(|f| f.name == family);
            if info.and_then(|f| (f.supported)(name, ctx)) != Some(true) {
                let ok: Vec<&str> = info
                    .map(|f| {
                        (f.names)()
                            .into_iter()
                            .filter(|n| (f.supported)(n, ctx) == Some(true))
                            .collect()
                    })
                    .unwrap_or_default();
                return Err(Error::Variant(format!(
                    "{family} variant {name} is not supported on adapter {}; supported: {}",
                    ctx.adapter_name(),
                    ok.join(", ")
                )));
            }
        }
        Ok(())
    }
}

impl fmt::Display for VariantOverrides {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let pairs: Vec<String> = self.iter().map(|(k, v)| format!("{k}={v}")).collect();
        f.write_str(&pairs.join(","))
    }
}

/// The variants a stretch of work ran, per family (a bench case's run).
pub type VariantsRan = BTreeMap<String, Vec<String>>;

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    enum Toy {
        Plain,
        Fast,
    }

    impl KernelVariant for Toy {
        fn all() -> &'static [Toy] {
            &[Toy::Plain, Toy::Fast]
        }
        fn name(self) -> &'static str {
            match self {
                Toy::Plain => "plain",
                Toy::Fast => "fast",
            }
        }
        fn is_supported(self, _: &Context) -> bool {
            true
        }
    }

    const TOY: Family<Toy> = Family::new("toy");

    #[test]
    fn parses_pairs_and_names_the_known_ones_on_error() {
        let fams = [TOY.info()];
        let o = VariantOverrides::parse_with(" toy = fast ,", &fams).unwrap();
        assert_eq!(o.get("toy"), Some("fast"));
        assert_eq!(o.to_string(), "toy=fast");
        assert!(VariantOverrides::parse_with("", &fams).unwrap().is_empty());
        let e = VariantOverrides::parse_with("toy=slow", &fams)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown toy variant \"slow\" (known: plain, fast)"),
            "{e}"
        );
        let e = VariantOverrides::parse_with("ray=fast", &fams)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown kernel family \"ray\" (known: toy=plain|fast)"),
            "{e}"
        );
        let e = VariantOverrides::parse_with("toy", &fams)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not family=variant"), "{e}");
        let e = VariantOverrides::parse_with("toy=fast,toy=plain", &fams)
            .unwrap_err()
            .to_string();
        assert!(e.contains("named twice"), "{e}");
        assert_eq!(Toy::parse("plain"), Some(Toy::Plain));
    }
}
