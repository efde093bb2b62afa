//! Prepreg material parameters, validated on construction (SI units).

use nalgebra::Matrix3;

/// In-plane (membrane) behaviour.
#[derive(Debug, Clone, PartialEq)]
pub enum Membrane {
    /// Isotropic: Young's modulus `young_pa` (Pa) and Poisson's ratio `poisson`.
    Isotropic { young_pa: f64, poisson: f64 },
    /// Orthotropic in the fibre frame: moduli along (`e1_pa`) and across (`e2_pa`) the fibres, major
    /// Poisson ratio `nu12`, in-plane shear modulus `g12_pa`; fibre direction at `angle_rad` from the
    /// ply's u axis, counter-clockwise.
    Orthotropic {
        e1_pa: f64,
        e2_pa: f64,
        nu12: f64,
        g12_pa: f64,
        angle_rad: f64,
    },
}

/// A validated material: every value finite, moduli and thickness positive, the membrane stiffness
/// positive definite.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    areal_density_kg_m2: f64,
    thickness_m: f64,
    membrane: Membrane,
    bending_rigidity_nm: f64,
}

/// A material parameter that is out of range; the field name is the JSON one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct MaterialError {
    pub field: &'static str,
    pub reason: String,
}

fn positive(field: &'static str, v: f64) -> Result<f64, MaterialError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(MaterialError {
            field,
            reason: format!("must be a positive finite number, got {v}"),
        })
    }
}

impl Material {
    /// Builds a material. `areal_density_kg_m2` in kg/m², `thickness_m` in m, `bending_rigidity_nm`
    /// (bending rigidity per unit width, B) in N·m.
    pub fn new(
        areal_density_kg_m2: f64,
        thickness_m: f64,
        membrane: Membrane,
        bending_rigidity_nm: f64,
    ) -> Result<Self, MaterialError> {
        if !(areal_density_kg_m2.is_finite() && areal_density_kg_m2 >= 0.0) {
            return Err(MaterialError {
                field: "areal_density",
                reason: format!("must be a finite number ≥ 0, got {areal_density_kg_m2}"),
            });
        }
        positive("thickness", thickness_m)?;
        positive("bending_rigidity", bending_rigidity_nm)?;
        match membrane {
            Membrane::Isotropic { young_pa, poisson } => {
                positive("membrane.young", young_pa)?;
                if !(poisson.is_finite() && poisson > -1.0 && poisson < 0.5) {
                    return Err(MaterialError {
                        field: "membrane.poisson",
                        reason: format!("must be in (-1, 0.5), got {poisson}"),
                    });
                }
            }
            Membrane::Orthotropic {
                e1_pa,
                e2_pa,
                nu12,
                g12_pa,
                angle_rad,
            } => {
                positive("membrane.e1", e1_pa)?;
                positive("membrane.e2", e2_pa)?;
                positive("membrane.g12", g12_pa)?;
                if !angle_rad.is_finite() {
                    return Err(MaterialError {
                        field: "membrane.angle",
                        reason: format!("must be finite, got {angle_rad}"),
                    });
                }
                // Positive-definite plane-stress compliance needs nu12² < E1/E2.
                if !(nu12.is_finite() && nu12 * nu12 < e1_pa / e2_pa) {
                    return Err(MaterialError {
                        field: "membrane.nu12",
                        reason: format!(
                            "must satisfy nu12² < e1/e2 = {}, got {nu12}",
                            e1_pa / e2_pa
                        ),
                    });
                }
            }
        }
        Ok(Self {
            areal_density_kg_m2,
            thickness_m,
            membrane,
            bending_rigidity_nm,
        })
    }

    /// Mass per unit area, kg/m².
    pub fn areal_density_kg_m2(&self) -> f64 {
        self.areal_density_kg_m2
    }
    /// Thickness, m.
    pub fn thickness_m(&self) -> f64 {
        self.thickness_m
    }
    /// Bending rigidity per unit width B, N·m.
    pub fn bending_rigidity_nm(&self) -> f64 {
        self.bending_rigidity_nm
    }
    /// The sheet's bending length (B / w)^(1/3), m, with w = areal density × `gravity_m_s2` its
    /// weight per area (N/m²): the length over which bending and weight balance (half the
    /// Peirce cantilever's overhang). Infinite without gravity.
    pub fn bending_length_m(&self, gravity_m_s2: f64) -> f64 {
        let w = self.areal_density_kg_m2 * gravity_m_s2.abs();
        if w > 0.0 {
            (self.bending_rigidity_nm / w).cbrt()
        } else {
            f64::INFINITY
        }
    }
    pub fn membrane(&self) -> &Membrane {
        &self.membrane
    }

    /// Angle of the material (fibre) frame from the ply's u axis, radians (0 when isotropic).
    pub fn frame_angle_rad(&self) -> f64 {
        match self.membrane {
            Membrane::Isotropic { .. } => 0.0,
            Membrane::Orthotropic { angle_rad, .. } => angle_rad,
        }
    }

    /// Plane-stress membrane stiffness per unit area, h·C (N/m), in the material frame, Voigt order
    /// (ε11, ε22, 2ε12) → (N11, N22, N12).
    pub fn membrane_stiffness(&self) -> Matrix3<f64> {
        let h = self.thickness_m;
        match self.membrane {
            Membrane::Isotropic {
                young_pa: e,
                poisson: nu,
            } => {
                let k = e * h / (1.0 - nu * nu);
                Matrix3::new(
                    k,
                    k * nu,
                    0.0,
                    k * nu,
                    k,
                    0.0,
                    0.0,
                    0.0,
                    k * (1.0 - nu) * 0.5,
                )
            }
            Membrane::Orthotropic {
                e1_pa,
                e2_pa,
                nu12,
                g12_pa,
                ..
            } => {
                let nu21 = nu12 * e2_pa / e1_pa;
                let d = 1.0 - nu12 * nu21;
                Matrix3::new(
                    h * e1_pa / d,
                    h * nu21 * e1_pa / d,
                    0.0,
                    h * nu12 * e2_pa / d,
                    h * e2_pa / d,
                    0.0,
                    0.0,
                    0.0,
                    h * g12_pa,
                )
            }
        }
    }

    /// A representative membrane stiffness E·h, N/m (the largest modulus times thickness).
    pub fn membrane_scale_n_m(&self) -> f64 {
        let c = self.membrane_stiffness();
        c[(0, 0)].max(c[(1, 1)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orthotropic_stiffness_is_symmetric_and_inverts_compliance() {
        let m = Material::new(
            0.3,
            2e-4,
            Membrane::Orthotropic {
                e1_pa: 1.2e11,
                e2_pa: 8e9,
                nu12: 0.3,
                g12_pa: 4e9,
                angle_rad: 0.3,
            },
            1e-3,
        )
        .unwrap();
        let c = m.membrane_stiffness();
        assert!((c[(0, 1)] - c[(1, 0)]).abs() < 1e-6 * c[(0, 1)]);
        // Uniaxial stress along fibre: strain = N/(E1 h) along, -nu12 N/(E1 h) across.
        let s = c.try_inverse().unwrap();
        assert!((s[(0, 0)] * 1.2e11 * 2e-4 - 1.0).abs() < 1e-12);
        assert!((s[(1, 0)] * 1.2e11 * 2e-4 + 0.3).abs() < 1e-12);
    }

    #[test]
    fn bad_values_name_the_field() {
        let iso = Membrane::Isotropic {
            young_pa: 1e9,
            poisson: 0.3,
        };
        assert_eq!(
            Material::new(0.3, -1e-3, iso.clone(), 1e-3)
                .unwrap_err()
                .field,
            "thickness"
        );
        assert_eq!(
            Material::new(f64::NAN, 1e-3, iso.clone(), 1e-3)
                .unwrap_err()
                .field,
            "areal_density"
        );
        assert_eq!(
            Material::new(0.3, 1e-3, iso, 0.0).unwrap_err().field,
            "bending_rigidity"
        );
        let bad = Membrane::Isotropic {
            young_pa: 1e9,
            poisson: 0.7,
        };
        assert_eq!(
            Material::new(0.3, 1e-3, bad, 1e-3).unwrap_err().field,
            "membrane.poisson"
        );
    }
}
