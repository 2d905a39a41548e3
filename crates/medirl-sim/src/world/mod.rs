//! The simulated world: a ground height field with materials, static primitives (trunks,
//! canopies, bollards, racks, benches, walls, buildings, underpass decks, parked cars) and
//! pedestrians that walk along paths. [`generate`] builds one from a seed; [`features`]
//! derives what the drivers and the evaluation need from it.

pub mod features;
pub mod generate;
mod objects;

use serde::Serialize;

/// Resolution of the ground height field: fine enough for 0.15 m stair treads and kerb edges.
pub const GROUND_CELL_M: f64 = 0.1;

/// What a surface is made of: it sets lidar reflectivity, roughness and the drivers' taste.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Material {
    Grass = 0,
    Asphalt = 1,
    Paving = 2,
    Stairs = 3,
    Concrete = 4,
    Bark = 5,
    Leaves = 6,
    Metal = 7,
    Wood = 8,
    Car = 9,
    Person = 10,
}

impl Material {
    /// Diffuse reflectivity at 905 nm, 0–1 (asphalt is dark, vegetation and paint bright).
    pub fn reflectivity(self) -> f64 {
        match self {
            Material::Grass => 0.45,
            Material::Asphalt => 0.12,
            Material::Paving => 0.3,
            Material::Stairs => 0.32,
            Material::Concrete => 0.35,
            Material::Bark => 0.25,
            Material::Leaves => 0.5,
            Material::Metal => 0.6,
            Material::Wood => 0.3,
            Material::Car => 0.2,
            Material::Person => 0.3,
        }
    }

    /// The material of a ground cell stored as a byte.
    pub fn from_u8(v: u8) -> Material {
        match v {
            1 => Material::Asphalt,
            2 => Material::Paving,
            3 => Material::Stairs,
            4 => Material::Concrete,
            5 => Material::Bark,
            6 => Material::Leaves,
            7 => Material::Metal,
            8 => Material::Wood,
            9 => Material::Car,
            10 => Material::Person,
            _ => Material::Grass,
        }
    }
}

/// What a primitive stands for; kept for the ground-truth layout and the mechanism counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Trunk,
    Canopy,
    Bollard,
    GatePost,
    BikeRack,
    Bench,
    Wall,
    Building,
    UnderpassDeck,
    UnderpassWall,
    ParkedCar,
    LampPost,
    Bin,
    /// A planter in the middle of a wide path: drivers pass on either side.
    Planter,
    /// A skip, works fence or parked van across a path's whole width: drivers leave the
    /// path over the verge's grass to pass it.
    Blockage,
}

/// A solid: vertical cylinder, yawed box, or (canopies) a porous spheroid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Shape {
    Cylinder {
        x: f64,
        y: f64,
        radius: f64,
        z0: f64,
        z1: f64,
    },
    Box {
        x: f64,
        y: f64,
        half_length: f64,
        half_width: f64,
        yaw: f64,
        z0: f64,
        z1: f64,
    },
    /// An ellipsoid of revolution; `density` is the chance a ray crossing it is stopped.
    Spheroid {
        x: f64,
        y: f64,
        z: f64,
        radius_xy: f64,
        radius_z: f64,
        density: f64,
    },
}

impl Shape {
    /// Axis-aligned footprint (x0, y0, x1, y1) and vertical extent (z0, z1).
    pub fn bounds(&self) -> ([f64; 4], [f64; 2]) {
        match *self {
            Shape::Cylinder {
                x,
                y,
                radius,
                z0,
                z1,
            } => ([x - radius, y - radius, x + radius, y + radius], [z0, z1]),
            Shape::Box {
                x,
                y,
                half_length,
                half_width,
                yaw,
                z0,
                z1,
            } => {
                let (s, c) = yaw.sin_cos();
                let ex = (half_length * c).abs() + (half_width * s).abs();
                let ey = (half_length * s).abs() + (half_width * c).abs();
                ([x - ex, y - ey, x + ex, y + ey], [z0, z1])
            }
            Shape::Spheroid {
                x,
                y,
                z,
                radius_xy,
                radius_z,
                ..
            } => (
                [x - radius_xy, y - radius_xy, x + radius_xy, y + radius_xy],
                [z - radius_z, z + radius_z],
            ),
        }
    }

    /// Whether the point (px, py) lies inside the footprint.
    pub fn covers(&self, px: f64, py: f64) -> bool {
        match *self {
            Shape::Cylinder { x, y, radius, .. } => (px - x).hypot(py - y) <= radius,
            Shape::Box {
                x,
                y,
                half_length,
                half_width,
                yaw,
                ..
            } => {
                let (s, c) = yaw.sin_cos();
                let (dx, dy) = (px - x, py - y);
                (dx * c + dy * s).abs() <= half_length && (-dx * s + dy * c).abs() <= half_width
            }
            Shape::Spheroid {
                x, y, radius_xy, ..
            } => (px - x).hypot(py - y) <= radius_xy,
        }
    }
}

/// One static object of the world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Primitive {
    pub kind: Kind,
    pub material: Material,
    #[serde(flatten)]
    pub shape: Shape,
}

/// A straight piece of the path network, ground level unless it climbs a terrace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PathSegment {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub width_m: f64,
    pub material: Material,
}

/// Named regions of relief, for the layout record and the mechanism counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Relief {
    /// A raised plaza or pavement edge: a 0.10–0.15 m step.
    Kerb,
    /// A lowered section of kerb where a path meets a plaza.
    DroppedKerb,
    /// A drivable slope up to a terrace.
    Ramp,
    /// Steps (0.15 m risers) up to a terrace: same mean slope as a steep ramp, not drivable.
    Stairs,
    /// A steep (about 1:5) but drivable ramp.
    SteepRamp,
    /// A road's carriageway, 0.10–0.15 m below the footways either side: the cart crosses
    /// it at dropped kerbs and does not drive along it.
    Road,
}

/// A rectangle of relief (axis aligned), as recorded in the layout.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReliefArea {
    pub relief: Relief,
    /// x0, y0, x1, y1 in metres.
    pub rect: [f64; 4],
}

/// A pedestrian walking to and fro along a straight stretch of path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pedestrian {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub speed_m_s: f64,
    pub phase_s: f64,
    pub radius_m: f64,
    pub height_m: f64,
}

impl Pedestrian {
    /// Position at time `t_s`: a triangle wave between the two ends.
    pub fn position(&self, t_s: f64) -> [f64; 2] {
        let length = (self.to[0] - self.from[0]).hypot(self.to[1] - self.from[1]);
        if length < 1e-6 {
            return self.from;
        }
        let walked = (t_s + self.phase_s) * self.speed_m_s;
        let cycle = walked.rem_euclid(2.0 * length);
        let along = if cycle <= length {
            cycle
        } else {
            2.0 * length - cycle
        } / length;
        [
            self.from[0] + along * (self.to[0] - self.from[0]),
            self.from[1] + along * (self.to[1] - self.from[1]),
        ]
    }
}

/// A row-major raster over the world, `col = ⌊x / cell⌋`, `row = ⌊y / cell⌋` (row 0 south).
#[derive(Clone, Debug)]
pub struct Raster<T> {
    pub rows: usize,
    pub cols: usize,
    pub cell_m: f64,
    pub data: Vec<T>,
}

impl<T: Copy> Raster<T> {
    /// A raster covering `width_m × height_m`, every cell `fill`.
    pub fn new(width_m: f64, height_m: f64, cell_m: f64, fill: T) -> Self {
        let cols = (width_m / cell_m).round() as usize;
        let rows = (height_m / cell_m).round() as usize;
        Raster {
            rows,
            cols,
            cell_m,
            data: vec![fill; rows * cols],
        }
    }

    /// The cell holding (x, y), or None outside.
    #[inline]
    pub fn index_of(&self, x: f64, y: f64) -> Option<usize> {
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let col = (x / self.cell_m) as usize;
        let row = (y / self.cell_m) as usize;
        (col < self.cols && row < self.rows).then_some(row * self.cols + col)
    }

    /// The value at (x, y), or `outside` beyond the edge.
    #[inline]
    pub fn at(&self, x: f64, y: f64, outside: T) -> T {
        self.index_of(x, y).map_or(outside, |i| self.data[i])
    }

    /// Centre (x, y) of the cell at `row`, `col`.
    #[inline]
    pub fn centre(&self, row: usize, col: usize) -> [f64; 2] {
        [
            (col as f64 + 0.5) * self.cell_m,
            (row as f64 + 0.5) * self.cell_m,
        ]
    }
}

/// Everything static about a world, plus its pedestrians.
#[derive(Clone, Debug)]
pub struct World {
    pub width_m: f64,
    pub height_m: f64,
    /// Ground height (m) at [`GROUND_CELL_M`]; piecewise constant, so steps are vertical faces.
    pub ground: Raster<f32>,
    /// The same ground without surface roughness: what kerbs, ramps and stairs are made of.
    pub structure: Raster<f32>,
    /// Ground material per ground cell, as [`Material`] bytes.
    pub material: Raster<u8>,
    pub primitives: Vec<Primitive>,
    pub paths: Vec<PathSegment>,
    pub relief: Vec<ReliefArea>,
    pub pedestrians: Vec<Pedestrian>,
    /// Places routes run between: path junctions and plaza centres.
    pub destinations: Vec<[f64; 2]>,
}

impl World {
    /// Ground height at (x, y); 0 outside the world.
    #[inline]
    pub fn ground_height(&self, x: f64, y: f64) -> f64 {
        self.ground.at(x, y, 0.0) as f64
    }

    /// The ground material at (x, y).
    #[inline]
    pub fn ground_material(&self, x: f64, y: f64) -> Material {
        Material::from_u8(self.material.at(x, y, 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pedestrians_walk_to_and_fro() {
        let p = Pedestrian {
            from: [0.0, 0.0],
            to: [10.0, 0.0],
            speed_m_s: 1.0,
            phase_s: 0.0,
            radius_m: 0.25,
            height_m: 1.7,
        };
        assert!((p.position(4.0)[0] - 4.0).abs() < 1e-9);
        assert!((p.position(14.0)[0] - 6.0).abs() < 1e-9);
    }

    #[test]
    fn a_yawed_box_covers_its_rotated_footprint() {
        let b = Shape::Box {
            x: 0.0,
            y: 0.0,
            half_length: 2.0,
            half_width: 0.5,
            yaw: std::f64::consts::FRAC_PI_2,
            z0: 0.0,
            z1: 1.0,
        };
        assert!(b.covers(0.0, 1.9));
        assert!(!b.covers(1.9, 0.0));
    }
}
