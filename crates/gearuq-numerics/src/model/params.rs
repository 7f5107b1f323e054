//! The gear's named parameters: one table gives each its API name, unit, valid range and how it may vary.

use std::fmt;

/// How a parameter's values are constrained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Domain {
    /// Strictly positive real.
    Positive,
    /// Zero or positive real.
    NonNegative,
    /// A real number strictly between the two bounds.
    Open(f64, f64),
    /// A whole number of at least the given value.
    Integer(u32),
}

/// Why a parameter cannot be made uncertain, or how smoothly the system depends on it when it can.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Variability {
    /// Fixed by the time grid or the tooth count: cannot be uncertain.
    Fixed(&'static str),
    /// May be uncertain. `matrices`: polynomial degree of M, C, K, F in this parameter (None: not polynomial);
    /// `static_state`: the same for the static deflection Qs.
    Uncertain {
        /// Polynomial degree of M, C, K, F in the parameter (None: not polynomial).
        matrices: Option<u32>,
        /// Polynomial degree of the static deflection Qs (None: not polynomial).
        static_state: Option<u32>,
    },
}

macro_rules! parameters {
    ($( $variant:ident => $name:literal, $unit:literal, $domain:expr, $var:expr, $doc:literal; )*) => {
        /// A named model parameter of the gear (docs/MODEL.md's table, by API name).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Parameter { $( #[doc = $doc] $variant, )* }

        impl Parameter {
            /// Every parameter, in table order.
            pub const ALL: &'static [Parameter] = &[$(Parameter::$variant,)*];

            /// The API name.
            pub fn name(self) -> &'static str { match self { $(Parameter::$variant => $name,)* } }

            /// The SI unit, or "1" for dimensionless.
            pub fn unit(self) -> &'static str { match self { $(Parameter::$variant => $unit,)* } }

            /// The values it may take.
            pub fn domain(self) -> Domain { match self { $(Parameter::$variant => $domain,)* } }

            /// Whether and how it may be uncertain.
            pub fn variability(self) -> Variability { match self { $(Parameter::$variant => $var,)* } }

            /// A one-line description.
            pub fn description(self) -> &'static str { match self { $(Parameter::$variant => $doc,)* } }
        }
    };
}

const MASS_ONLY: Variability = Variability::Uncertain { matrices: Some(1), static_state: Some(0) };
const STIFFNESS: Variability = Variability::Uncertain { matrices: Some(1), static_state: None };
const DAMPING: Variability = Variability::Uncertain { matrices: Some(1), static_state: Some(0) };

parameters! {
    Density => "density", "kg/m^3", Domain::Positive, MASS_ONLY, "Material density of the wheels.";
    MotorTorque => "motor_torque", "N m", Domain::NonNegative,
        Variability::Uncertain { matrices: Some(1), static_state: Some(1) }, "Motor torque on wheel 11.";
    BearingStiffnessX1 => "bearing_stiffness_x1", "N/m", Domain::Positive, STIFFNESS, "Bearing stiffness of block 1 along x.";
    BearingStiffnessY1 => "bearing_stiffness_y1", "N/m", Domain::Positive, STIFFNESS, "Bearing stiffness of block 1 along y.";
    BearingStiffnessX2 => "bearing_stiffness_x2", "N/m", Domain::Positive, STIFFNESS, "Bearing stiffness of block 2 along x.";
    BearingStiffnessY2 => "bearing_stiffness_y2", "N/m", Domain::Positive, STIFFNESS, "Bearing stiffness of block 2 along y.";
    ShaftStiffness1 => "shaft_stiffness_1", "N m/rad", Domain::Positive, STIFFNESS, "Torsional stiffness of shaft 1 (wheels 11-12).";
    ShaftStiffness2 => "shaft_stiffness_2", "N m/rad", Domain::Positive, STIFFNESS, "Torsional stiffness of shaft 2 (wheels 21-22).";
    TeethPinion => "teeth_pinion", "1", Domain::Integer(1),
        Variability::Fixed("a tooth count is a whole number"), "Number of teeth of the pinion (Z12).";
    TeethWheel => "teeth_wheel", "1", Domain::Integer(1),
        Variability::Fixed("a tooth count is a whole number"), "Number of teeth of the wheel (Z21).";
    Module => "module", "m", Domain::Positive,
        Variability::Uncertain { matrices: Some(4), static_state: None }, "Gear module.";
    ContactRatio => "contact_ratio", "1", Domain::Open(1.0, 2.0),
        Variability::Fixed("it sets the stiffness schedule, which must be the same for every sample"),
        "Contact ratio eps (between 1 and 2: one or two tooth pairs in contact).";
    PressureAngleDeg => "pressure_angle_deg", "deg", Domain::Open(0.0, 90.0),
        Variability::Uncertain { matrices: None, static_state: None }, "Pressure angle, in degrees.";
    Width => "width", "m", Domain::Positive, MASS_ONLY, "Face width of the wheels.";
    MeshStiffnessMean => "mesh_stiffness_mean", "N/m", Domain::Positive, STIFFNESS, "Mean mesh stiffness kc.";
    MotorSpeedRpm => "motor_speed_rpm", "rpm", Domain::Positive,
        Variability::Fixed("it sets the mesh period and so the time grid, which must be the same for every sample"),
        "Motor speed; the mesh period is 60 / (rpm * Z12).";
    RayleighAlpha => "rayleigh_alpha", "1/s", Domain::NonNegative, DAMPING, "Rayleigh damping coefficient on M.";
    RayleighBeta => "rayleigh_beta", "s", Domain::NonNegative, DAMPING, "Rayleigh damping coefficient on the mean stiffness.";
    WheelRadius => "wheel_radius", "1", Domain::Positive,
        Variability::Uncertain { matrices: Some(4), static_state: Some(0) },
        "Dimensionless multiplier s on every wheel's radius (masses and inertias), nominal 1.";
}

impl Parameter {
    /// Looks a parameter up by its API name.
    pub fn from_name(name: &str) -> Option<Parameter> {
        Parameter::ALL.iter().copied().find(|p| p.name() == name)
    }

    /// Whether `value` lies in the parameter's domain; the reason when it does not.
    pub fn check(self, value: f64) -> Result<(), String> {
        if !value.is_finite() {
            return Err("must be a finite number".into());
        }
        match self.domain() {
            Domain::Positive if value <= 0.0 => Err("must be greater than 0".into()),
            Domain::NonNegative if value < 0.0 => Err("must be 0 or greater".into()),
            Domain::Open(lo, hi) if value <= lo || value >= hi => {
                Err(format!("must lie strictly between {lo} and {hi}"))
            }
            Domain::Integer(min) if value.fract() != 0.0 || value < min as f64 => {
                Err(format!("must be a whole number of at least {min}"))
            }
            _ => Ok(()),
        }
    }
}

impl fmt::Display for Parameter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A value for every parameter, indexed by [`Parameter`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterSet {
    values: [f64; Parameter::ALL.len()],
}

impl ParameterSet {
    /// docs/MODEL.md's preset `guerine2015`.
    pub fn guerine2015() -> Self {
        use Parameter::*;
        let mut set = ParameterSet { values: [0.0; Parameter::ALL.len()] };
        for (p, v) in [
            (Density, 7860.0),
            (MotorTorque, 200.0),
            (BearingStiffnessX1, 1e7),
            (BearingStiffnessY1, 1e7),
            (BearingStiffnessX2, 1e7),
            (BearingStiffnessY2, 1e7),
            (ShaftStiffness1, 1e5),
            (ShaftStiffness2, 1e5),
            (TeethPinion, 40.0),
            (TeethWheel, 50.0),
            (Module, 4e-3),
            (ContactRatio, 1.7341),
            (PressureAngleDeg, 20.0),
            (Width, 0.02),
            (MeshStiffnessMean, 2e8),
            (MotorSpeedRpm, 1500.0),
            (RayleighAlpha, 50.0),
            (RayleighBeta, 5e-6),
            (WheelRadius, 1.0),
        ] {
            set.set(p, v);
        }
        set
    }

    /// The value of `p`.
    pub fn get(&self, p: Parameter) -> f64 {
        self.values[p as usize]
    }

    /// Sets the value of `p`.
    pub fn set(&mut self, p: Parameter, value: f64) {
        self.values[p as usize] = value;
    }

    /// Every parameter with its value, in table order.
    pub fn iter(&self) -> impl Iterator<Item = (Parameter, f64)> + '_ {
        Parameter::ALL.iter().map(|&p| (p, self.get(p)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_are_unique() {
        for &p in Parameter::ALL {
            assert_eq!(Parameter::from_name(p.name()), Some(p));
        }
        assert_eq!(Parameter::from_name("no_such_thing"), None);
    }

    #[test]
    fn preset_values_lie_in_their_domains() {
        let set = ParameterSet::guerine2015();
        for (p, v) in set.iter() {
            assert!(p.check(v).is_ok(), "{p} = {v}");
        }
        assert!(Parameter::ContactRatio.check(2.0).is_err());
        assert!(Parameter::TeethPinion.check(39.5).is_err());
        assert!(Parameter::Density.check(f64::NAN).is_err());
    }
}
