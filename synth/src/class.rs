//! The eight office classes of the thesis' section 4.2 (sink, stairs, printer, fridge, sofa,
//! chair, table, monitor): their order, indices and names. Below both [`crate::objects`] (how
//! each class is drawn) and [`crate::office`] (the data set), which use it.

use serde::{Deserialize, Serialize};

/// One of the eight office classes; the discriminant is the class index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OfficeClass {
    Sink = 0,
    Stairs = 1,
    Printer = 2,
    Fridge = 3,
    Sofa = 4,
    Chair = 5,
    Table = 6,
    Monitor = 7,
}

impl OfficeClass {
    /// The eight classes in class order (section 4.2's list).
    pub const ALL: [OfficeClass; 8] = [
        OfficeClass::Sink,
        OfficeClass::Stairs,
        OfficeClass::Printer,
        OfficeClass::Fridge,
        OfficeClass::Sofa,
        OfficeClass::Chair,
        OfficeClass::Table,
        OfficeClass::Monitor,
    ];

    /// The class index (0..8).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The class of index `index`, if `index < 8`.
    pub fn from_index(index: usize) -> Option<OfficeClass> {
        OfficeClass::ALL.get(index).copied()
    }

    /// The lowercase name (folder names, JSON).
    pub fn name(self) -> &'static str {
        match self {
            OfficeClass::Sink => "sink",
            OfficeClass::Stairs => "stairs",
            OfficeClass::Printer => "printer",
            OfficeClass::Fridge => "fridge",
            OfficeClass::Sofa => "sofa",
            OfficeClass::Chair => "chair",
            OfficeClass::Table => "table",
            OfficeClass::Monitor => "monitor",
        }
    }
}
