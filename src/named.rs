//! The `named!` macro: lowercase names for unit enums, shared by the configuration's and the
//! evaluators' choices.

/// A unit enum spelled by lowercase names: `Display` writes the name, `FromStr` reads it and
/// names the allowed ones when it cannot (the command line parses these through `FromStr`).
macro_rules! named {
    ($t:ty, $what:literal, $($v:path => $n:literal),+) => {
        impl $t {
            /// The names, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($n),+];

            /// The name as written in the configuration file.
            pub fn name(self) -> &'static str {
                match self {
                    $($v => $n),+
                }
            }
        }

        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $t {
            type Err = String;

            fn from_str(s: &str) -> std::result::Result<Self, String> {
                match s {
                    $($n => Ok($v),)+
                    other => Err(format!(
                        "{} `{other}`; allowed: {}",
                        $what,
                        <$t>::NAMES.join(", ")
                    )),
                }
            }
        }
    };
}
pub(crate) use named;
