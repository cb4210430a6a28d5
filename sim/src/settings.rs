//! Simulator settings that shape a demonstration; stored in every `dataset.json`.

use serde::{Deserialize, Serialize};

/// How the arm's joints follow the IK path (docs/sim.md, "World" and "Multibody arm").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmDrive {
    /// A Rapier multibody on the fixed base whose joint position motors track the path.
    Motors,
    /// Links are kinematic bodies posed by forward kinematics every physics step: an ideal
    /// joint servo, the drive of every dataset made before the motors were the default.
    Kinematic,
}

impl ArmDrive {
    /// What a `dataset.json` without `arm` means: datasets were generated with the kinematic
    /// arm until the drive was recorded.
    fn unrecorded() -> Self {
        ArmDrive::Kinematic
    }

    /// The drive's name in `--arm` and `dataset.json`.
    pub fn name(self) -> &'static str {
        match self {
            ArmDrive::Motors => "motors",
            ArmDrive::Kinematic => "kinematic",
        }
    }
}

impl std::str::FromStr for ArmDrive {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "motors" => Ok(ArmDrive::Motors),
            "kinematic" => Ok(ArmDrive::Kinematic),
            _ => Err(format!(
                "unknown arm drive {s:?}: expected motors or kinematic"
            )),
        }
    }
}

impl std::fmt::Display for ArmDrive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Defaults are LANRO's as the paper's authors used it (spec §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSettings {
    /// Physics rate (500 Hz).
    pub physics_hz: u32,
    /// Physics steps per control step (20, so control runs at 25 Hz).
    pub substeps: u32,
    /// Largest end-effector move per control step and axis, metres (0.04).
    pub max_step_m: f32,
    /// Rendered side before downsampling to the dataset's image size (84).
    pub render_size: u32,
    /// Welds a grasped object to the hand. Off by default; every result reports it.
    pub grasp_assist: bool,
    /// How the arm is driven (motors).
    #[serde(default = "ArmDrive::unrecorded")]
    pub arm: ArmDrive,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            physics_hz: 500,
            substeps: 20,
            max_step_m: 0.04,
            render_size: 84,
            grasp_assist: false,
            arm: ArmDrive::Motors,
        }
    }
}

impl SimSettings {
    /// Refuse settings the simulator cannot run, naming the field.
    pub fn check(&self) -> Result<(), String> {
        let bad = |field: &str, why: &str| Err(format!("sim.{field}: {why}"));
        if !(50..=10_000).contains(&self.physics_hz) {
            return bad("physics_hz", "must be within 50..=10000");
        }
        if self.substeps == 0 {
            return bad("substeps", "must be at least 1");
        }
        if !(self.max_step_m > 0.0 && self.max_step_m <= 0.5) {
            return bad("max_step_m", "must be within (0, 0.5] metres");
        }
        if !(16..=1024).contains(&self.render_size) {
            return bad("render_size", "must be within 16..=1024 pixels");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_bad_fields_are_named() {
        assert!(SimSettings::default().check().is_ok());
        let zero = SimSettings {
            substeps: 0,
            ..SimSettings::default()
        };
        assert!(zero.check().unwrap_err().contains("sim.substeps"));
    }

    #[test]
    fn the_drive_reads_back_by_name_and_an_unrecorded_one_was_kinematic() {
        for arm in [ArmDrive::Motors, ArmDrive::Kinematic] {
            assert_eq!(arm.name().parse::<ArmDrive>(), Ok(arm));
            let json = serde_json::to_string(&arm).unwrap();
            assert_eq!(json, format!("\"{}\"", arm.name()));
        }
        assert!("servo".parse::<ArmDrive>().unwrap_err().contains("servo"));
        let old = r#"{"physics_hz":500,"substeps":20,"max_step_m":0.04,"render_size":84,"grasp_assist":false}"#;
        let read: SimSettings = serde_json::from_str(old).unwrap();
        assert_eq!(read.arm, ArmDrive::Kinematic);
        let now = serde_json::to_string(&SimSettings::default()).unwrap();
        assert!(now.contains(r#""arm":"motors""#), "{now}");
    }
}
