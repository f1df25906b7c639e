//! The registry: every plant model and every control law, one line each. Everything that is a
//! list of models or laws is generated from these two lists, in this crate (the `plant.model`
//! and `controller.law` names, the parameter tables, `config print`, the n dispatch
//! [`with_dof`](crate::with_dof)) and in the engine (the known-part and law dispatch). A model's
//! n is dispatched because it is written here: a line whose n is not the model's own fails to
//! compile (`PlantModel<n>` is not implemented), and so does a table key that is not the model's
//! `TABLE`. Adding a model or a law: docs/extending.md.
//!
//! A line is `table: Variant => path::Type, n;` for a plant model (`[plant.<table>]`,
//! `PlantModel::<Variant>`, `impl fuzzyloop_plant::PlantModel<n> for Type`) and
//! `table: Variant => path::Family;` for a law (`[controller.<table>]`, `LawKind::<Variant>`,
//! `impl fuzzyloop_control::LawFamily for Family`, whose `NAME` is `table`).

/// Calls `$m! { <one line per plant model> }`.
#[macro_export]
macro_rules! plant_models {
    ($m:ident) => {
        $m! {
            motor: DcMotorLugre => ::fuzzyloop_plant::DcMotorLuGre, 1;
            arm: TwoLinkArm => ::fuzzyloop_plant::TwoLinkArm, 2;
            chain: SerialChain => ::fuzzyloop_plant::SerialChain, 6;
            pendulum: Pendulum => ::fuzzyloop_plant::pendulum::Pendulum, 1;
        }
    };
}

/// Calls `$m! { <one line per control law> }`.
#[macro_export]
macro_rules! control_laws {
    ($m:ident) => {
        $m! {
            robust: Robust => ::fuzzyloop_control::Robust;
            baseline: Baseline => ::fuzzyloop_control::Baseline;
            pid: Pid => ::fuzzyloop_control::pid::Pid;
        }
    };
}

/// `Serialize`, `Deserialize`, `JsonSchema` and `Display` of a registry enum by its names:
/// `$ty` has `ALL`, `name()` and `from_name()`; `$what` names it in the error of an unknown
/// name ("unknown plant model `x`, expected one of motor, arm, …").
#[macro_export]
macro_rules! by_name {
    ($ty:ty, $what:literal) => {
        impl schemars::JsonSchema for $ty {
            fn schema_name() -> std::borrow::Cow<'static, str> {
                stringify!($ty).into()
            }
            fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
                let names: Vec<_> = Self::ALL.iter().map(|m| m.name()).collect();
                schemars::json_schema!({ "type": "string", "enum": names })
            }
        }

        impl serde::Serialize for $ty {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> serde::Deserialize<'de> for $ty {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let name = <String as serde::Deserialize>::deserialize(d)?;
                Self::from_name(&name).ok_or_else(|| {
                    let names: Vec<_> = Self::ALL.iter().map(|m| m.name()).collect();
                    serde::de::Error::custom(format!(
                        concat!("unknown ", $what, " `{}`, expected one of {}"),
                        name,
                        names.join(", ")
                    ))
                })
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

/// `a == b` at compile time (for the registry's checks).
pub const fn same_str(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}
