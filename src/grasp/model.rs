//! Simulated grasp verdicts.
//!
//! **Jaw force.** A two-way NiTi spring pulls the tendon with a force that
//! grows with the austenite fraction ξ of its wire, which rises over the
//! austenite transformation window `[A_s, A_f]`. With the window as a smooth
//! step, `F_jaw(T) = F_max · ξ(T)`, `ξ = s((T − A_s)/(A_f − A_s))`,
//! `s(x) = 3x² − 2x³` clamped to [0, 1].
//!
//! **Holding.** Two jaws squeeze the object; it stays put if friction carries
//! its weight with a safety margin: `2 · μ · F_jaw ≥ k · m · g`.
//! **Crushing.** A fragile object is damaged when `F_jaw > F_crush`.
//!
//! All constants are **assumptions**, chosen so that the simulation reproduces
//! the paper's observations (light fragile objects held at 35 °C, the plug
//! socket at ≈ 42 °C, heavier bottles higher): `A_s = 25 °C`,
//! `A_f = 80 °C`, `F_max = 4 N`, `k = 1.5`. Replace them from a force gauge
//! before trusting the verdicts; on hardware the verdict comes from an observer.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

const G_M_PER_S2: f64 = 9.81;

/// The SMA actuator's force law and the holding criterion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspModel {
    pub austenite_start_c: f64,
    pub austenite_finish_c: f64,
    pub max_jaw_force_n: f64,
    pub safety_factor: f64,
}

impl Default for GraspModel {
    fn default() -> Self {
        GraspModel {
            austenite_start_c: 25.0,
            austenite_finish_c: 80.0,
            max_jaw_force_n: 4.0,
            safety_factor: 1.5,
        }
    }
}

/// An object to grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GraspObject {
    pub name: String,
    /// Mass, grams.
    pub mass_g: f64,
    /// Friction coefficient between jaw pads and the object.
    pub friction: f64,
    /// Jaw force that damages it; `None` for sturdy objects.
    pub crush_force_n: Option<f64>,
}

/// How a job names its object: a catalog entry, or every property spelled out.
/// On the wire it is one object ([`ObjectFields`]): `name` alone picks the
/// catalog entry; `mass_g` and `friction` (and optionally `crush_force_n`)
/// with it describe a custom object. Anything else is refused by name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ObjectFields", into = "ObjectFields")]
pub enum ObjectSpec {
    Custom(GraspObject),
    Catalog { name: String },
}

/// A grasp job's `object`, as sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectFields {
    /// A catalog name (grape, small_pastry, thread_spool, plug_socket,
    /// metal_adhesive_bottle, acetone_bottle) alone, or a custom object's name.
    pub name: String,
    /// Custom object: mass in grams, (0, 1000].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_g: Option<f64>,
    /// Custom object: friction coefficient between jaw pads and the object, (0, 2].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<f64>,
    /// Custom object: jaw force in newtons that damages it; omit for sturdy objects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crush_force_n: Option<f64>,
}

impl TryFrom<ObjectFields> for ObjectSpec {
    type Error = String;

    fn try_from(f: ObjectFields) -> Result<Self, String> {
        match (f.mass_g, f.friction) {
            (None, None) if f.crush_force_n.is_none() => Ok(ObjectSpec::Catalog { name: f.name }),
            (Some(mass_g), Some(friction)) => Ok(ObjectSpec::Custom(GraspObject {
                name: f.name,
                mass_g,
                friction,
                crush_force_n: f.crush_force_n,
            })),
            _ => Err(format!(
                "a custom object needs both mass_g and friction (crush_force_n is optional); \
                 to pick {:?} from the catalog send only its name",
                f.name
            )),
        }
    }
}

impl From<ObjectSpec> for ObjectFields {
    fn from(s: ObjectSpec) -> Self {
        match s {
            ObjectSpec::Catalog { name } => ObjectFields {
                name,
                mass_g: None,
                friction: None,
                crush_force_n: None,
            },
            ObjectSpec::Custom(o) => ObjectFields {
                name: o.name,
                mass_g: Some(o.mass_g),
                friction: Some(o.friction),
                crush_force_n: o.crush_force_n,
            },
        }
    }
}

/// The outcome of holding an object at a temperature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Held,
    Slipped,
    Crushed,
}

/// The paper's six objects (its Table 3 has no numbers in its text: these are assumptions).
pub fn catalog() -> Vec<GraspObject> {
    let o = |name: &str, mass_g, friction, crush: Option<f64>| GraspObject {
        name: name.into(),
        mass_g,
        friction,
        crush_force_n: crush,
    };
    vec![
        o("grape", 8.0, 0.5, Some(1.5)),
        o("small_pastry", 15.0, 0.6, Some(1.0)),
        o("thread_spool", 20.0, 0.5, None),
        o("plug_socket", 55.0, 0.45, None),
        o("metal_adhesive_bottle", 90.0, 0.35, None),
        o("acetone_bottle", 150.0, 0.3, None),
    ]
}

/// Longest object name a job may carry (names are stored and listed with every job).
pub const MAX_NAME_CHARS: usize = 64;

impl ObjectSpec {
    /// The object this spec names, or an error naming the unknown catalog entry.
    pub fn resolve(&self) -> Result<GraspObject, String> {
        let name = match self {
            ObjectSpec::Custom(o) => &o.name,
            ObjectSpec::Catalog { name } => name,
        };
        let chars = name.chars().count();
        if chars == 0 || chars > MAX_NAME_CHARS || name.chars().any(char::is_control) {
            return Err(format!(
                "the object's name must be 1–{MAX_NAME_CHARS} characters without control characters (got {chars})"
            ));
        }
        match self {
            ObjectSpec::Custom(o) => {
                if !(o.mass_g.is_finite() && o.mass_g > 0.0 && o.mass_g <= 1000.0) {
                    return Err(format!("mass_g {} must be within (0, 1000]", o.mass_g));
                }
                if !(o.friction.is_finite() && o.friction > 0.0 && o.friction <= 2.0) {
                    return Err(format!("friction {} must be within (0, 2]", o.friction));
                }
                if o.crush_force_n.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
                    return Err("crush_force_n must be positive".into());
                }
                Ok(o.clone())
            }
            ObjectSpec::Catalog { name } => catalog()
                .into_iter()
                .find(|o| &o.name == name)
                .ok_or_else(|| {
                    let names: Vec<String> = catalog().into_iter().map(|o| o.name).collect();
                    format!(
                        "unknown object {name:?}; the catalog has {}",
                        names.join(", ")
                    )
                }),
        }
    }
}

impl GraspModel {
    /// Austenite fraction at a temperature.
    pub fn austenite_fraction(&self, temp_c: f64) -> f64 {
        let x = ((temp_c - self.austenite_start_c)
            / (self.austenite_finish_c - self.austenite_start_c))
            .clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    }

    pub fn jaw_force_n(&self, temp_c: f64) -> f64 {
        self.max_jaw_force_n * self.austenite_fraction(temp_c)
    }

    /// Jaw force the object needs not to slip.
    pub fn required_force_n(&self, object: &GraspObject) -> f64 {
        self.safety_factor * object.mass_g / 1000.0 * G_M_PER_S2 / (2.0 * object.friction)
    }

    pub fn verdict(&self, object: &GraspObject, temp_c: f64) -> Verdict {
        self.verdict_of(object, &[temp_c])
    }

    /// The verdict for the springs of a gripper together, at their
    /// temperatures. The object sits between the jaws, so both contacts carry
    /// the same normal force, and the jaws can only squeeze as hard as the
    /// weaker spring pulls: the grip force is the smallest spring's
    /// `F_jaw(T_i)`. With one spring (both jaws on one tendon) it is that
    /// spring's. No temperature: slipped.
    pub fn verdict_of(&self, object: &GraspObject, temps_c: &[f64]) -> Verdict {
        let force = temps_c
            .iter()
            .map(|&t| self.jaw_force_n(t))
            .fold(f64::INFINITY, f64::min);
        if !force.is_finite() {
            return Verdict::Slipped;
        }
        if object.crush_force_n.is_some_and(|crush| force > crush) {
            Verdict::Crushed
        } else if force >= self.required_force_n(object) {
            Verdict::Held
        } else {
            Verdict::Slipped
        }
    }

    /// The lowest whole-degree temperature from `start_c` that holds `object`, if any up to `max_c`.
    pub fn grasp_temperature_c(
        &self,
        object: &GraspObject,
        start_c: f64,
        step_c: f64,
        max_c: f64,
    ) -> Option<f64> {
        let mut t = start_c;
        while t <= max_c + 1e-9 {
            match self.verdict(object, t) {
                Verdict::Held => return Some(t),
                Verdict::Crushed => return None,
                Verdict::Slipped => t += step_c,
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catalog_reproduces_the_papers_grasp_temperatures() {
        let m = GraspModel::default();
        let t = |name: &str| {
            let o = ObjectSpec::Catalog { name: name.into() }.resolve().unwrap();
            m.grasp_temperature_c(&o, 35.0, 1.0, 80.0)
        };
        // Light, fragile objects at 35 °C (the paper's Fig. 12a–c).
        assert_eq!(t("grape"), Some(35.0));
        assert_eq!(t("small_pastry"), Some(35.0));
        assert_eq!(t("thread_spool"), Some(35.0));
        // Heavier ones in the paper's 42–78 °C.
        let plug = t("plug_socket").unwrap();
        assert_eq!(plug, 42.0, "the paper held the plug socket at 42 °C");
        let bottle = t("metal_adhesive_bottle").unwrap();
        let acetone = t("acetone_bottle").unwrap();
        assert!(
            plug < bottle && bottle < acetone && acetone <= 78.0,
            "{plug} {bottle} {acetone}"
        );
    }

    #[test]
    fn fragile_objects_crush_when_squeezed_hard() {
        let m = GraspModel::default();
        let grape = ObjectSpec::Catalog {
            name: "grape".into(),
        }
        .resolve()
        .unwrap();
        assert_eq!(m.verdict(&grape, 35.0), Verdict::Held);
        assert_eq!(m.verdict(&grape, 60.0), Verdict::Crushed);
        assert_eq!(m.verdict(&grape, 26.0), Verdict::Slipped);
    }

    #[test]
    fn specs_are_validated() {
        assert!(
            ObjectSpec::Catalog {
                name: "anvil".into()
            }
            .resolve()
            .unwrap_err()
            .contains("grape")
        );
        let bad = ObjectSpec::Custom(GraspObject {
            name: "x".into(),
            mass_g: -1.0,
            friction: 0.5,
            crush_force_n: None,
        });
        assert!(bad.resolve().is_err());
        let spec: ObjectSpec = serde_json::from_str(r#"{"name":"grape"}"#).unwrap();
        assert!(matches!(spec, ObjectSpec::Catalog { .. }));
        let spec: ObjectSpec = serde_json::from_str(
            r#"{"name":"egg","mass_g":60,"friction":0.4,"crush_force_n":2.5}"#,
        )
        .unwrap();
        assert!(matches!(spec, ObjectSpec::Custom(_)));
    }
}
