//! Enums whose variants have fixed names (controllers, scenarios,
//! optimisers, export formats, job statuses): each name is written once, in
//! the enum's [`named_enum!`] declaration, and everything that lists or
//! parses the names (`Display`, `FromStr` messages, CLI help and errors, the
//! OpenAPI contract test) reads them from there.

/// An enum whose variants each have one fixed name.
pub trait Named: Copy + Sized + 'static {
    /// Every variant, in declaration order.
    const ALL: &'static [Self];
    /// Their names, in the same order.
    const NAMES: &'static [&'static str];

    fn name(self) -> &'static str;

    /// The variant of that exact name.
    fn from_name(s: &str) -> Option<Self> {
        Self::NAMES
            .iter()
            .position(|n| *n == s)
            .map(|i| Self::ALL[i])
    }

    /// The names as a list for messages: `a, b, c`.
    fn name_list() -> String {
        Self::NAMES.join(", ")
    }
}

/// Declares an enum with a name per variant, `ALL`, `NAMES`, `name()`,
/// [`Named`] and `Display`. Parsing stays with each enum's `FromStr`, whose
/// error is its own, but is built on [`Named::from_name`] and
/// [`Named::name_list`].
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $enum:ident {
            $($(#[$vmeta:meta])* $variant:ident = $text:literal,)+
        }
    ) => {
        $(#[$meta])*
        $vis enum $enum {
            $($(#[$vmeta])* $variant,)+
        }

        impl $enum {
            /// Every variant, in declaration order.
            pub const ALL: [$enum; [$($text),+].len()] = [$($enum::$variant),+];
            /// Their names, in the same order.
            pub const NAMES: [&'static str; [$($text),+].len()] = [$($text),+];

            /// The name used on the command line, in files and over HTTP.
            pub const fn name(self) -> &'static str {
                match self {
                    $($enum::$variant => $text,)+
                }
            }
        }

        impl $crate::names::Named for $enum {
            const ALL: &'static [Self] = &$enum::ALL;
            const NAMES: &'static [&'static str] = &$enum::NAMES;
            fn name(self) -> &'static str {
                $enum::name(self)
            }
        }

        impl ::std::fmt::Display for $enum {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}
pub(crate) use named_enum;

/// A message is one line even when it quotes the input (an unknown key
/// holding a newline, say): control characters, and the line and
/// paragraph separators U+2028 and U+2029, are written as escapes.
pub fn one_line(s: String) -> String {
    let breaks = |c: char| c.is_control() || c == '\u{2028}' || c == '\u{2029}';
    if !s.chars().any(breaks) {
        return s;
    }
    s.chars()
        .map(|c| {
            if breaks(c) {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::Named;
    use crate::control::ControllerKind;
    use crate::export::Format;
    use crate::optim::OptimizerKind;
    use crate::sim::ScenarioName;
    use crate::store::JobStatus;

    /// serde spells each variant as its name: files, HTTP and the CLI agree.
    fn serde_matches<
        T: Named + serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
    >() {
        for &v in T::ALL {
            let json = serde_json::to_value(v).unwrap();
            assert_eq!(json, serde_json::Value::from(v.name()), "{v:?}");
            assert_eq!(serde_json::from_value::<T>(json).unwrap(), v);
        }
    }

    #[test]
    fn serde_spells_every_variant_by_its_name() {
        serde_matches::<ControllerKind>();
        serde_matches::<ScenarioName>();
        serde_matches::<OptimizerKind>();
        serde_matches::<JobStatus>();
    }

    #[test]
    fn names_parse_back_and_messages_list_them() {
        fn check<T: Named + std::str::FromStr + PartialEq + std::fmt::Debug>()
        where
            T::Err: std::fmt::Display,
        {
            assert_eq!(T::ALL.len(), T::NAMES.len());
            for &v in T::ALL {
                assert_eq!(T::from_name(v.name()), Some(v));
                assert_eq!(v.name().parse::<T>().ok(), Some(v));
            }
            let e = "no-such-name"
                .parse::<T>()
                .expect_err("refused")
                .to_string();
            assert!(e.contains(&T::name_list()), "{e}");
        }
        check::<ControllerKind>();
        check::<ScenarioName>();
        check::<OptimizerKind>();
        check::<Format>();
    }
}
