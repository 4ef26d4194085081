//! The slung load: a box with cable attachments and a square marker on its top face.

use super::body::V3;

/// Load geometry and mass properties (the thesis box by default).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadParams {
    pub mass_kg: f64,
    /// Box size x, y, z (FRD), m.
    pub size_m: [f64; 3],
    pub inertia_kg_m2: [f64; 3],
    /// Attachments sit on the top face on this radius, evenly spaced, one per drone.
    pub attach_radius_m: f64,
    /// Height of the attachments relative to the centre (FRD z; negative is above).
    pub attach_z_m: f64,
    /// Side of the square marker centred on the top face, m.
    pub marker_side_m: f64,
    pub drag_cd_area_m2: f64,
}

impl LoadParams {
    /// Thesis load: 1.62 kg, 0.3 x 0.3 x 0.2 m, attachments 0.1 m from the centre on the top face.
    pub fn thesis() -> Self {
        let mut p = Self {
            mass_kg: 1.62,
            size_m: [0.3, 0.3, 0.2],
            inertia_kg_m2: [0.0; 3],
            attach_radius_m: 0.1,
            attach_z_m: -0.1,
            marker_side_m: 0.12,
            drag_cd_area_m2: 0.0,
        };
        p.set_mass(1.62);
        p
    }

    /// Sets the mass and the solid-box inertia that goes with it.
    pub fn set_mass(&mut self, mass_kg: f64) {
        let [a, b, c] = self.size_m;
        self.mass_kg = mass_kg;
        self.inertia_kg_m2 = [
            mass_kg * (b * b + c * c) / 12.0,
            mass_kg * (a * a + c * c) / 12.0,
            mass_kg * (a * a + b * b) / 12.0,
        ];
    }

    /// Attachment of cable `i` of `n` in the load frame: angle 2 pi i / n from the load's x axis.
    pub fn attachment_frd(&self, i: usize, n: usize) -> V3 {
        let th = std::f64::consts::TAU * i as f64 / n as f64;
        V3::new(
            self.attach_radius_m * th.cos(),
            self.attach_radius_m * th.sin(),
            self.attach_z_m,
        )
    }

    /// Bottom corners and top corners in the load frame (ground contact points).
    pub fn corners_frd(&self) -> [V3; 8] {
        let [a, b, c] = self.size_m.map(|v| v / 2.0);
        let mut out = [V3::zeros(); 8];
        let mut k = 0;
        for sz in [1.0, -1.0] {
            for sx in [1.0, -1.0] {
                for sy in [1.0, -1.0] {
                    out[k] = V3::new(sx * a, sy * b, sz * c);
                    k += 1;
                }
            }
        }
        out
    }

    /// The marker's corners in the load frame, in OpenCV ArUco / IPPE_SQUARE order.
    ///
    /// Marker frame: x along the load's x, y along the load's -y, z out of the top face (load -z).
    /// Corners in that frame are (-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0).
    pub fn marker_corners_frd(&self) -> [V3; 4] {
        let h = self.marker_side_m / 2.0;
        let top = -self.size_m[2] / 2.0;
        let marker = [[-h, h], [h, h], [h, -h], [-h, -h]];
        marker.map(|[x, y]| V3::new(x, -y, top))
    }
}
