//! The modules' motor constants: from a motor current (ACT_FCUR, A) to the joint torque the
//! push-force estimator expects, and back (for the emulator).
//!
//! The constants are read from a TOML file, `config/lwa3-motors.toml` in the repository (the
//! bundled copy, [`MotorTable::bundled`]) or a lab's own ([`MotorTable::load`]). Every value in
//! the bundled file is an unverified placeholder: nothing here has met a real LWA3.
//!
//! # The model
//! For a module with torque constant `k_t` (N m/A) and gear ratio `N`, the torque its motor
//! applies to the joint is `k_t N I` (gear losses are lumped into the friction). Part of it is
//! spent on the joint's own friction, `f(qd) = f_c r(qd) + b qd` with Coulomb friction `f_c`,
//! viscous friction `b` and `r(qd) = clamp(qd / v_db, -1, 1)`: the Coulomb term ramps from zero
//! at rest to full strength at the dead band's edge `v_db`. At rest static friction can take any
//! value in `[-f_c, f_c]` and its sign is unknown, so none is removed there; the ramp keeps the
//! estimate continuous as a slow joint's measured velocity flickers around zero.
//!
//! [`MotorConstants::joint_torque_nm`] returns `k_t N I - f(qd)`: the torque the motor delivers
//! to the link, which is what `slp_control::dynamics` calls the motor torque
//! (`tau = M qdd + C + g - J^T F`; joint friction is not in that model). Within the dead band
//! the static friction stays in the estimate, up to `f_c` per joint; the force estimator's
//! free-motion baseline absorbs what of it is steady over a push.

use crate::text::line_of;
use std::path::Path;

use serde::Deserialize;

use super::consts::{LWA3_MODULE_IDS, MODULE_ID_MAX};
use crate::N_JOINTS;

/// Where the bundled table lives in the repository.
pub const BUNDLED_PATH: &str = "config/lwa3-motors.toml";

/// The bundled table's text (the repository's `config/lwa3-motors.toml`, compiled in).
const BUNDLED_TEXT: &str = include_str!("../../../config/lwa3-motors.toml");

/// One module's motor constants (joint side unless said otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorConstants {
    /// The module id.
    pub id: u8,
    /// Motor torque per amp, N m/A.
    pub torque_constant_nm_a: f64,
    /// Motor turns per joint turn.
    pub gear_ratio: f64,
    /// Coulomb friction, N m.
    pub coulomb_friction_nm: f64,
    /// Viscous friction, N m s/rad.
    pub viscous_friction_nm_s_rad: f64,
    /// Joint speed below which the Coulomb term ramps down to zero at rest, rad/s.
    pub coulomb_deadband_rad_s: f64,
}

impl MotorConstants {
    /// Joint torque per amp, N m/A: `k_t N`.
    #[must_use]
    pub fn nm_per_a(&self) -> f64 {
        self.torque_constant_nm_a * self.gear_ratio
    }

    /// The joint friction at joint velocity `qd_rad_s`, N m (signed, opposing the motion; see
    /// the module doc). NaN for a NaN velocity.
    #[must_use]
    pub fn friction_nm(&self, qd_rad_s: f64) -> f64 {
        let ramp = (qd_rad_s / self.coulomb_deadband_rad_s).clamp(-1.0, 1.0);
        self.coulomb_friction_nm * ramp + self.viscous_friction_nm_s_rad * qd_rad_s
    }

    /// The torque the motor delivers to the link at current `current_a` and joint velocity
    /// `qd_rad_s`, N m: `k_t N I - f(qd)`.
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn joint_torque_nm(&self, current_a: f64, qd_rad_s: f64) -> f64 {
        self.nm_per_a() * current_a - self.friction_nm(qd_rad_s)
    }

    /// The current that delivers `torque_nm` to the link at joint velocity `qd_rad_s`, A: the
    /// inverse of [`Self::joint_torque_nm`].
    #[must_use]
    pub fn current_for_a(&self, torque_nm: f64, qd_rad_s: f64) -> f64 {
        (torque_nm + self.friction_nm(qd_rad_s)) / self.nm_per_a()
    }
}

/// The motor constants of the seven modules, base to tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorTable {
    modules: [MotorConstants; N_JOINTS],
}

/// What was wrong with a motor-constants file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MotorTableError {
    /// The file could not be read.
    #[error("{origin}: cannot read the motor constants: {message}")]
    Read {
        /// The file.
        origin: String,
        /// The OS error.
        message: String,
    },
    /// Not TOML, or TOML of the wrong shape (an unknown or missing key, a wrong type).
    #[error("{origin}, line {line}: {message}")]
    Syntax {
        /// The file.
        origin: String,
        /// 1-based line.
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// An entry for a module the arm does not have.
    #[error("{origin}: module {module} is not one of the arm's modules {expected:?}")]
    UnknownModule {
        /// The file.
        origin: String,
        /// The id in the file.
        module: i64,
        /// The arm's module ids.
        expected: [u8; N_JOINTS],
    },
    /// Two entries for one module.
    #[error("{origin}: module {module} is listed twice")]
    DuplicateModule {
        /// The file.
        origin: String,
        /// The id.
        module: u8,
    },
    /// No entry for one of the arm's modules (too few entries; too many show as an unknown or
    /// a duplicate module).
    #[error(
        "{origin}: module {module} has no entry ({listed} [[modules]] entries for the arm's {expected} modules)"
    )]
    MissingModule {
        /// The file.
        origin: String,
        /// The first module without an entry.
        module: u8,
        /// Entries in the file.
        listed: usize,
        /// Modules of the arm.
        expected: usize,
    },
    /// A value out of its range.
    #[error("{origin}: {field} is {value}; it must be {rule}")]
    BadValue {
        /// The file.
        origin: String,
        /// Which value (`module 3 gear_ratio`, `coulomb_deadband_rad_s`).
        field: String,
        /// The value.
        value: f64,
        /// What it must be.
        rule: &'static str,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTable {
    coulomb_deadband_rad_s: f64,
    modules: Vec<RawModule>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModule {
    id: i64,
    torque_constant_nm_a: f64,
    gear_ratio: f64,
    coulomb_friction_nm: f64,
    viscous_friction_nm_s_rad: f64,
}

fn check(
    origin: &str,
    field: impl FnOnce() -> String,
    value: f64,
    zero_allowed: bool,
) -> Result<f64, MotorTableError> {
    let ok = value.is_finite() && (value > 0.0 || (zero_allowed && value == 0.0));
    if ok {
        return Ok(value);
    }
    Err(MotorTableError::BadValue {
        origin: origin.to_owned(),
        field: field(),
        value,
        rule: if zero_allowed {
            "finite and >= 0"
        } else {
            "finite and > 0"
        },
    })
}

impl MotorTable {
    /// Parses a motor-constants file (the format of `config/lwa3-motors.toml`) for an arm with
    /// `module_ids` (base to tip); `origin` names the file in errors.
    ///
    /// # Errors
    /// [`MotorTableError`]: not TOML, an unknown or missing key, an
    /// unknown, duplicate or missing module (so not one entry per module), a value that is not finite or out of its range
    /// (torque constant, gear ratio and dead band > 0; frictions >= 0).
    pub fn parse(
        text: &str,
        origin: &str,
        module_ids: &[u8; N_JOINTS],
    ) -> Result<Self, MotorTableError> {
        let raw: RawTable = toml::from_str(text).map_err(|e| MotorTableError::Syntax {
            origin: origin.to_owned(),
            line: e.span().map_or(1, |s| line_of(text, s.start)),
            message: e.message().trim().to_owned(),
        })?;
        let deadband = check(
            origin,
            || "coulomb_deadband_rad_s".to_owned(),
            raw.coulomb_deadband_rad_s,
            false,
        )?;
        let mut slots: [Option<MotorConstants>; N_JOINTS] = [None; N_JOINTS];
        for m in &raw.modules {
            let slot = u8::try_from(m.id)
                .ok()
                .filter(|&id| (1..=MODULE_ID_MAX).contains(&id))
                .and_then(|id| module_ids.iter().position(|&x| x == id))
                .ok_or_else(|| MotorTableError::UnknownModule {
                    origin: origin.to_owned(),
                    module: m.id,
                    expected: *module_ids,
                })?;
            let id = module_ids[slot];
            if slots[slot].is_some() {
                return Err(MotorTableError::DuplicateModule {
                    origin: origin.to_owned(),
                    module: id,
                });
            }
            let field = |name: &str| format!("module {id} {name}");
            slots[slot] = Some(MotorConstants {
                id,
                torque_constant_nm_a: check(
                    origin,
                    || field("torque_constant_nm_a"),
                    m.torque_constant_nm_a,
                    false,
                )?,
                gear_ratio: check(origin, || field("gear_ratio"), m.gear_ratio, false)?,
                coulomb_friction_nm: check(
                    origin,
                    || field("coulomb_friction_nm"),
                    m.coulomb_friction_nm,
                    true,
                )?,
                viscous_friction_nm_s_rad: check(
                    origin,
                    || field("viscous_friction_nm_s_rad"),
                    m.viscous_friction_nm_s_rad,
                    true,
                )?,
                coulomb_deadband_rad_s: deadband,
            });
        }
        let mut modules = [MotorConstants {
            id: 0,
            torque_constant_nm_a: 0.0,
            gear_ratio: 0.0,
            coulomb_friction_nm: 0.0,
            viscous_friction_nm_s_rad: 0.0,
            coulomb_deadband_rad_s: deadband,
        }; N_JOINTS];
        for (i, slot) in slots.iter().enumerate() {
            modules[i] = slot.ok_or_else(|| MotorTableError::MissingModule {
                origin: origin.to_owned(),
                module: module_ids[i],
                listed: raw.modules.len(),
                expected: N_JOINTS,
            })?;
        }
        Ok(Self { modules })
    }

    /// Reads and parses the file at `path` (see [`Self::parse`]).
    ///
    /// # Errors
    /// [`MotorTableError::Read`] when it cannot be read, else as [`Self::parse`].
    pub fn load(path: &Path, module_ids: &[u8; N_JOINTS]) -> Result<Self, MotorTableError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| MotorTableError::Read {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &origin, module_ids)
    }

    /// The repository's `config/lwa3-motors.toml` (compiled in) for the LWA3's module ids 1..=7:
    /// unverified placeholders.
    ///
    /// # Errors
    /// Only if that file is broken (a test parses it).
    pub fn bundled() -> Result<Self, MotorTableError> {
        Self::parse(BUNDLED_TEXT, BUNDLED_PATH, &LWA3_MODULE_IDS)
    }

    /// The modules' constants, base to tip.
    #[must_use]
    pub fn modules(&self) -> &[MotorConstants; N_JOINTS] {
        &self.modules
    }

    /// The constants of module id `id`.
    #[must_use]
    pub fn for_module(&self, id: u8) -> Option<&MotorConstants> {
        self.modules.iter().find(|m| m.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDS: [u8; N_JOINTS] = LWA3_MODULE_IDS;

    /// A valid file for modules 1..=7 (k_t N = 10 N m/A, f_c = 1 N m, b = 0.5 N m s/rad, dead
    /// band 0.01 rad/s) with the line of module `edit` that starts with `key` replaced by `line`
    /// (none when `key` is empty).
    fn file_with(edit: u8, key: &str, line: &str) -> String {
        let mut s = String::from("coulomb_deadband_rad_s = 0.01\n");
        for id in 1..=7u8 {
            s.push_str("\n[[modules]]\n");
            let lines = [
                format!("id = {id}"),
                "torque_constant_nm_a = 0.1".to_owned(),
                "gear_ratio = 100.0".to_owned(),
                "coulomb_friction_nm = 1.0".to_owned(),
                "viscous_friction_nm_s_rad = 0.5".to_owned(),
            ];
            for l in lines {
                if id == edit && !key.is_empty() && l.starts_with(key) {
                    s.push_str(line);
                } else {
                    s.push_str(&l);
                }
                s.push('\n');
            }
        }
        s
    }

    fn err(text: &str) -> String {
        match MotorTable::parse(text, "motors.toml", &IDS) {
            Ok(t) => panic!("accepted: {t:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_bundled_file_parses_and_marks_every_value_unverified() {
        let t = MotorTable::bundled().unwrap();
        for (i, m) in t.modules().iter().enumerate() {
            assert_eq!(usize::from(m.id), i + 1);
            assert!(m.nm_per_a() > 0.0);
        }
        // Every module value line says it is unverified.
        for line in BUNDLED_TEXT.lines() {
            let code = line.split('#').next().unwrap_or("").trim();
            if code.contains('=') && !code.starts_with("id") {
                let commented =
                    line.contains("unverified") || code.starts_with("coulomb_deadband_rad_s");
                assert!(commented, "no 'unverified' on: {line}");
            }
        }
        // 10 A gives the URDF effort limit, as the file's derivation says.
        let limits = [370.0, 370.0, 176.0, 176.0, 41.6, 20.1, 9.6];
        for (m, lim) in t.modules().iter().zip(limits) {
            assert!((m.nm_per_a() * 10.0 - lim).abs() < 1e-9, "{m:?}");
        }
    }

    #[test]
    fn a_valid_file_in_any_order_maps_to_the_arms_module_order() {
        let t = MotorTable::parse(&file_with(0, "", ""), "m", &IDS).unwrap();
        assert_eq!(t.for_module(3).unwrap().gear_ratio, 100.0);
        // Module ids 11..17 in a different order.
        let ids = [17, 16, 15, 14, 13, 12, 11];
        let text = file_with(0, "", "").replace("id = ", "id = 1");
        let t = MotorTable::parse(&text, "m", &ids).unwrap();
        let got: Vec<u8> = t.modules().iter().map(|m| m.id).collect();
        assert_eq!(got, ids.to_vec());
    }

    #[test]
    fn torque_and_current_are_inverse_and_friction_opposes_motion() {
        let m = MotorTable::parse(&file_with(0, "", ""), "m", &IDS)
            .unwrap()
            .modules()[0];
        // k_t N = 10 N m/A; f_c = 1 N m, b = 0.5 N m s/rad, dead band 0.01 rad/s.
        assert_eq!(m.joint_torque_nm(2.0, 0.0), 20.0);
        assert!((m.joint_torque_nm(2.0, 0.2) - (20.0 - 1.0 - 0.1)).abs() < 1e-12);
        assert!((m.joint_torque_nm(2.0, -0.2) - (20.0 + 1.0 + 0.1)).abs() < 1e-12);
        // Half the Coulomb term at half the dead band.
        assert!((m.friction_nm(0.005) - (0.5 + 0.0025)).abs() < 1e-12);
        for (tau, qd) in [(3.0, 0.0), (-7.5, 0.3), (0.2, -0.004), (12.0, -1.5)] {
            let i = m.current_for_a(tau, qd);
            assert!((m.joint_torque_nm(i, qd) - tau).abs() < 1e-12, "{tau} {qd}");
        }
        assert!(m.joint_torque_nm(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn not_toml_is_refused_with_its_line() {
        let e = err("coulomb_deadband_rad_s = 0.01\n[[modules]\nid = 1\n");
        assert!(e.starts_with("motors.toml, line 2:"), "{e}");
    }

    #[test]
    fn unknown_and_missing_keys_are_refused_by_name() {
        let text = file_with(4, "gear_ratio", "gear_ratio = 100.0\nefficiency = 0.9");
        let line = line_of(&text, text.find("efficiency").unwrap());
        let e = err(&text);
        assert!(
            e.starts_with(&format!(
                "motors.toml, line {line}: unknown field `efficiency`"
            )),
            "{e}"
        );
        let e = err(&file_with(2, "gear_ratio", ""));
        assert!(e.contains("missing field `gear_ratio`"), "{e}");
        let e = err(&file_with(0, "", "").replace("coulomb_deadband_rad_s = 0.01\n", ""));
        assert!(e.contains("missing field `coulomb_deadband_rad_s`"), "{e}");
        let e = err(&file_with(3, "gear_ratio", "gear_ratio = \"160\""));
        assert!(e.contains("invalid type"), "{e}");
    }

    #[test]
    fn too_few_or_too_many_entries_and_unknown_or_duplicate_modules_are_refused() {
        let all = file_with(0, "", "");
        let six = &all[..all.rfind("[[modules]]").unwrap()];
        assert_eq!(
            err(six),
            "motors.toml: module 7 has no entry (6 [[modules]] entries for the arm's 7 modules)"
        );
        let eight = format!("{all}\n{}", &all[all.rfind("[[modules]]").unwrap()..]);
        assert_eq!(err(&eight), "motors.toml: module 7 is listed twice");
        let e = err(&file_with(5, "id", "id = 9"));
        assert_eq!(
            e,
            "motors.toml: module 9 is not one of the arm's modules [1, 2, 3, 4, 5, 6, 7]"
        );
        let e = err(&file_with(5, "id", "id = -3"));
        assert!(e.contains("module -3 is not one of"), "{e}");
        assert_eq!(
            err(&file_with(5, "id", "id = 4")),
            "motors.toml: module 4 is listed twice"
        );
        // A file for another arm's ids.
        let e = MotorTable::parse(&all, "m", &[1, 2, 3, 4, 5, 6, 8]).unwrap_err();
        assert_eq!(
            e,
            MotorTableError::UnknownModule {
                origin: "m".into(),
                module: 7,
                expected: [1, 2, 3, 4, 5, 6, 8],
            }
        );
        assert!(err("").contains("missing field"), "{}", err(""));
    }

    #[test]
    fn non_finite_zero_and_negative_values_are_refused_with_the_module_and_field() {
        let cases = [
            (
                file_with(3, "torque_constant_nm_a", "torque_constant_nm_a = 0.0"),
                "motors.toml: module 3 torque_constant_nm_a is 0; it must be finite and > 0",
            ),
            (
                file_with(2, "torque_constant_nm_a", "torque_constant_nm_a = -0.1"),
                "motors.toml: module 2 torque_constant_nm_a is -0.1; it must be finite and > 0",
            ),
            (
                file_with(6, "gear_ratio", "gear_ratio = nan"),
                "motors.toml: module 6 gear_ratio is NaN; it must be finite and > 0",
            ),
            (
                file_with(1, "coulomb_friction_nm", "coulomb_friction_nm = -1.0"),
                "motors.toml: module 1 coulomb_friction_nm is -1; it must be finite and >= 0",
            ),
            (
                file_with(
                    7,
                    "viscous_friction_nm_s_rad",
                    "viscous_friction_nm_s_rad = inf",
                ),
                "motors.toml: module 7 viscous_friction_nm_s_rad is inf; it must be finite and >= 0",
            ),
            (
                file_with(0, "", "").replace(
                    "coulomb_deadband_rad_s = 0.01",
                    "coulomb_deadband_rad_s = 0.0",
                ),
                "motors.toml: coulomb_deadband_rad_s is 0; it must be finite and > 0",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(err(&text), want);
        }
        // Zero friction is allowed.
        let t = file_with(1, "coulomb_friction_nm", "coulomb_friction_nm = 0.0");
        assert!(MotorTable::parse(&t, "m", &IDS).is_ok());
    }

    #[test]
    fn an_unreadable_file_names_the_path() {
        let e = MotorTable::load(Path::new("/nonexistent/motors.toml"), &IDS).unwrap_err();
        let text = e.to_string();
        assert!(
            text.starts_with("/nonexistent/motors.toml: cannot read the motor constants:"),
            "{text}"
        );
    }
}
