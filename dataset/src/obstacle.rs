use serde::{Deserialize, Serialize};

/// The paper's five obstacle shapes. The `u8` code is what `/obstacles/kind` stores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// A box cut along the diagonal plane through two opposite edges: a wedge.
    HalfBox = 0,
    Box = 1,
    HalfSphere = 2,
    Cone = 3,
    SquarePyramid = 4,
}

impl ObstacleKind {
    pub const ALL: [ObstacleKind; 5] = [
        ObstacleKind::HalfBox,
        ObstacleKind::Box,
        ObstacleKind::HalfSphere,
        ObstacleKind::Cone,
        ObstacleKind::SquarePyramid,
    ];

    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(code: u8) -> Option<ObstacleKind> {
        ObstacleKind::ALL.get(code as usize).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            ObstacleKind::HalfBox => "half_box",
            ObstacleKind::Box => "box",
            ObstacleKind::HalfSphere => "half_sphere",
            ObstacleKind::Cone => "cone",
            ObstacleKind::SquarePyramid => "square_pyramid",
        }
    }
}

/// One placed obstacle: its shape in local coordinates is `kind` scaled by `size` (full extent
/// along each local axis), then rotated by `rotation` (row-major, local -> world) and moved to
/// `centre` (the centre of its local bounding box).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObstacleRecord {
    pub kind: ObstacleKind,
    pub centre: [f32; 3],
    pub size: [f32; 3],
    pub rotation: [[f32; 3]; 3],
}
