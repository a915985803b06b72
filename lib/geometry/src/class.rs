use serde::{Deserialize, Serialize};

/// Semantic class of an object, aligned with `autoware_perception_msgs/ObjectClassification`
/// labels so that conversion to and from messages is a lookup, not a guess.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    /// Label 0: an object of no known class.
    Unknown,
    /// Label 1: a car (KITTI `Car` and `Van`).
    Car,
    /// Label 2: a truck.
    Truck,
    /// Label 3: a bus.
    Bus,
    /// Label 4: a trailer.
    Trailer,
    /// Label 5: a motorcycle.
    Motorcycle,
    /// Label 6: a bicycle with its rider (KITTI `Cyclist`).
    Bicycle,
    /// Label 7: a pedestrian.
    Pedestrian,
}

/// Display colours of detectors (sRGB), by the detector's position in a list of inputs, for
/// the same views as [`ObjectClass::colour`]; detectors past the last reuse them in turn.
/// Muted and apart from the class hues, since detections are drawn as outlines beside tracks.
pub const DETECTOR_COLOURS: [[u8; 3]; 6] = [
    [90, 90, 90],
    [200, 160, 0],
    [0, 150, 90],
    [150, 90, 40],
    [100, 140, 200],
    [170, 110, 170],
];

/// A class name or label number that no [`ObjectClass`] stands for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown object class {0:?} (known: unknown, car, truck, bus, trailer, motorcycle, bicycle, pedestrian)")]
pub struct UnknownClass(pub String);

impl ObjectClass {
    /// Every class, in label order.
    pub const ALL: [ObjectClass; 8] = [
        ObjectClass::Unknown,
        ObjectClass::Car,
        ObjectClass::Truck,
        ObjectClass::Bus,
        ObjectClass::Trailer,
        ObjectClass::Motorcycle,
        ObjectClass::Bicycle,
        ObjectClass::Pedestrian,
    ];

    /// The `ObjectClassification.label` value (UNKNOWN=0 ... PEDESTRIAN=7).
    pub fn label(self) -> u8 {
        self as u8
    }

    /// The class for an `ObjectClassification.label` value.
    pub fn from_label(label: u8) -> Result<Self, UnknownClass> {
        Self::ALL
            .get(label as usize)
            .copied()
            .ok_or_else(|| UnknownClass(label.to_string()))
    }

    /// Lower-case name, as used in `class_id` strings, configs and tables.
    pub fn name(self) -> &'static str {
        match self {
            ObjectClass::Unknown => "unknown",
            ObjectClass::Car => "car",
            ObjectClass::Truck => "truck",
            ObjectClass::Bus => "bus",
            ObjectClass::Trailer => "trailer",
            ObjectClass::Motorcycle => "motorcycle",
            ObjectClass::Bicycle => "bicycle",
            ObjectClass::Pedestrian => "pedestrian",
        }
    }

    /// The class's display colour (sRGB), one palette for every view the project draws: the
    /// markers on `/tracks/markers` and `/predictions/markers`, `ppt render` and the study
    /// report's scenes. Distinct hues for the road users, grey for unknown.
    pub fn colour(self) -> [u8; 3] {
        match self {
            ObjectClass::Unknown => [150, 150, 150],
            ObjectClass::Car => [30, 120, 255],
            ObjectClass::Truck => [0, 180, 180],
            ObjectClass::Bus => [140, 70, 230],
            ObjectClass::Trailer => [120, 120, 40],
            ObjectClass::Motorcycle => [255, 140, 0],
            ObjectClass::Bicycle => [230, 40, 160],
            ObjectClass::Pedestrian => [240, 50, 40],
        }
    }

    /// Parses a lower- or mixed-case class name.
    pub fn from_name(name: &str) -> Result<Self, UnknownClass> {
        let lower = name.trim().to_ascii_lowercase();
        Self::ALL
            .iter()
            .copied()
            .find(|c| c.name() == lower)
            .ok_or_else(|| UnknownClass(name.to_string()))
    }

    /// True for classes that move like vehicles (lanes, bicycle model), false for pedestrians.
    pub fn is_vehicle(self) -> bool {
        !matches!(self, ObjectClass::Pedestrian | ObjectClass::Unknown)
    }
}

impl std::fmt::Display for ObjectClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ObjectClass {
    type Err = UnknownClass;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_name(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_has_its_own_colour() {
        for (i, a) in ObjectClass::ALL.iter().enumerate() {
            for b in &ObjectClass::ALL[i + 1..] {
                assert_ne!(a.colour(), b.colour(), "{a:?} and {b:?} share a colour");
            }
        }
    }

    #[test]
    fn labels_and_names_round_trip() {
        for c in ObjectClass::ALL {
            assert_eq!(ObjectClass::from_label(c.label()).unwrap(), c);
            assert_eq!(ObjectClass::from_name(c.name()).unwrap(), c);
        }
        assert_eq!(ObjectClass::Pedestrian.label(), 7);
        assert!(ObjectClass::from_label(8).is_err());
        assert!(ObjectClass::from_name("Car").is_ok());
        assert!(ObjectClass::from_name("spaceship").is_err());
    }
}
