//! A rectangle of a scene, [`BlockBox`], and its intersection over union
//! IoU(A, B) = |A ∩ B| / |A ∪ B| (the PASCAL VOC overlap, Everingham et al., IJCV 2010): the
//! blocks of the localizer ([`crate::vision::localize`]), of the grid
//! ([`crate::vision::grid`]) and of the detector's non-maximum suppression.

use serde::{Deserialize, Serialize};

/// A rectangle of the scene: top-left `(x, y)`, width `w`, height `h`, in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct BlockBox {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width.
    pub w: u32,
    /// Height.
    pub h: u32,
}

impl BlockBox {
    /// The area in pixels.
    pub fn area(&self) -> u64 {
        u64::from(self.w) * u64::from(self.h)
    }

    /// Intersection over union, `|A ∩ B| / |A ∪ B|`, in `[0, 1]`; 0 when both are empty.
    pub fn iou(&self, other: &BlockBox) -> f64 {
        let overlap = |a0: u32, al: u32, b0: u32, bl: u32| {
            let lo = u64::from(a0.max(b0));
            let hi = (u64::from(a0) + u64::from(al)).min(u64::from(b0) + u64::from(bl));
            hi.saturating_sub(lo)
        };
        let inter =
            overlap(self.x, self.w, other.x, other.w) * overlap(self.y, self.h, other.y, other.h);
        let union = self.area() + other.area() - inter;
        if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        }
    }

    /// Whether the box lies inside a `width×height` image (and is not empty).
    pub(crate) fn fits(&self, width: u32, height: u32) -> bool {
        self.w > 0
            && self.h > 0
            && u64::from(self.x) + u64::from(self.w) <= u64::from(width)
            && u64::from(self.y) + u64::from(self.h) <= u64::from(height)
    }
}
