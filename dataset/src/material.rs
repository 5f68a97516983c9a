use serde::{Deserialize, Serialize};

/// The three simulated materials. The `u8` code is what `particle_type` stores on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Material {
    Water = 0,
    Sand = 1,
    Snow = 2,
}

impl Material {
    pub const ALL: [Material; 3] = [Material::Water, Material::Sand, Material::Snow];

    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(code: u8) -> Option<Material> {
        Material::ALL.get(code as usize).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Material::Water => "water",
            Material::Sand => "sand",
            Material::Snow => "snow",
        }
    }
}

/// Constitutive parameters of one material, as the solver used them. SI units.
/// Fields that a material does not use are zero (e.g. `friction_angle_deg` for water).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialParams {
    pub density: f64,
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
    /// Sand: Drucker-Prager friction angle.
    #[serde(default)]
    pub friction_angle_deg: f64,
    /// Snow: critical compression and stretch (Stomakhin et al. 2013).
    #[serde(default)]
    pub critical_compression: f64,
    #[serde(default)]
    pub critical_stretch: f64,
    /// Snow: hardening coefficient xi in exp(xi (1 - J_p)).
    #[serde(default)]
    pub hardening: f64,
    /// Coulomb friction coefficient against the floor, the walls and the obstacles. Unset, it
    /// follows the material's own friction: tan(friction_angle_deg), which is 0 (free slip) for
    /// a material without a friction angle. A scene file stores the value used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boundary_friction: Option<f64>,
}

impl MaterialParams {
    pub const FIELDS: [&'static str; 8] = [
        "density",
        "youngs_modulus",
        "poisson_ratio",
        "friction_angle_deg",
        "critical_compression",
        "critical_stretch",
        "hardening",
        "boundary_friction",
    ];

    /// The boundary friction coefficient the solver uses (see `boundary_friction`).
    pub fn boundary_friction(&self) -> f64 {
        self.boundary_friction
            .unwrap_or_else(|| self.friction_angle_deg.to_radians().tan())
    }

    pub fn to_array(&self) -> [f64; 8] {
        [
            self.density,
            self.youngs_modulus,
            self.poisson_ratio,
            self.friction_angle_deg,
            self.critical_compression,
            self.critical_stretch,
            self.hardening,
            self.boundary_friction(),
        ]
    }

    pub fn from_array(a: [f64; 8]) -> Self {
        MaterialParams {
            density: a[0],
            youngs_modulus: a[1],
            poisson_ratio: a[2],
            friction_angle_deg: a[3],
            critical_compression: a[4],
            critical_stretch: a[5],
            hardening: a[6],
            boundary_friction: Some(a[7]),
        }
    }

    /// Lame parameters (mu, lambda).
    pub fn lame(&self) -> (f64, f64) {
        let (e, nu) = (self.youngs_modulus, self.poisson_ratio);
        (e / (2.0 * (1.0 + nu)), e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)))
    }
}
