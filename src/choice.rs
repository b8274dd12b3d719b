//! Options whose values are a short fixed list of names: the CLI's
//! spelling, the checkpoint info's and the reports'. Each such enum says
//! its values and names once; parsing and its error wording are here.

/// An enum chosen by name.
pub trait Choice: Copy + PartialEq + Sized + 'static {
    /// Every value, in the order errors list them.
    const ALL: &'static [Self];
    /// The option as an error names it, with its article ("a contact volume").
    const WHAT: &'static str;

    /// The name on the command line and in checkpoint info.
    fn name(self) -> &'static str;

    /// The value named `s`; the error lists every name.
    fn parse(s: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .copied()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("{s:?} is not {}: expected {}", Self::WHAT, names::<Self>()))
    }
}

/// "a, b or c".
fn names<C: Choice>() -> String {
    let all: Vec<&str> = C::ALL.iter().map(|v| v.name()).collect();
    match all.split_last() {
        None => String::new(),
        Some((last, [])) => last.to_string(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// serde by `Choice::name` (what checkpoint info and presets store).
#[cfg(feature = "models")]
#[macro_export]
macro_rules! serde_by_name {
    ($t:ty) => {
        impl serde::Serialize for $t {
            fn serialize<S: serde::Serializer>(
                &self,
                s: S,
            ) -> std::result::Result<S::Ok, S::Error> {
                s.serialize_str($crate::choice::Choice::name(*self))
            }
        }
        impl<'de> serde::Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(
                d: D,
            ) -> std::result::Result<Self, D::Error> {
                let s = <String as serde::Deserialize>::deserialize(d)?;
                <$t as $crate::choice::Choice>::parse(&s).map_err(serde::de::Error::custom)
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::Choice;

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Three {
        A,
        B,
        C,
    }

    impl Choice for Three {
        const ALL: &'static [Three] = &[Three::A, Three::B, Three::C];
        const WHAT: &'static str = "a letter";
        fn name(self) -> &'static str {
            match self {
                Three::A => "a",
                Three::B => "b",
                Three::C => "c",
            }
        }
    }

    #[test]
    fn parse_finds_each_name_and_lists_them_all() {
        for &v in Three::ALL {
            assert_eq!(Three::parse(v.name()), Ok(v));
        }
        assert_eq!(
            Three::parse("d").unwrap_err(),
            "\"d\" is not a letter: expected a, b or c"
        );
    }
}
