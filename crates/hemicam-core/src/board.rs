//! A planar checkerboard, shared by the simulator (which renders it) and calibration
//! (which measures it).

use nalgebra::Point3;

/// A checkerboard: `cols × rows` inner corners, squares of `square_mm`. Board frame:
/// origin at the first inner corner, x along the columns, y along the rows, z into the
/// board — OpenCV's object points (i·s, j·s, 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Board {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side (mm).
    pub square_mm: f64,
}

impl Board {
    /// The inner corners in the board frame, row by row.
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        let s = self.square_mm;
        (0..self.rows)
            .flat_map(|j| (0..self.cols).map(move |i| Point3::new(i as f64 * s, j as f64 * s, 0.0)))
            .collect()
    }
}
