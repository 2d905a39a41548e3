//! Sensor-to-vehicle transforms: the frame tree of `/tf_static`, walked from a sensor's
//! frame to the vehicle's, with `--extrinsic` overrides.

use crate::pose::{StampedTransform, Transform};
use std::collections::HashMap;

/// Sensor-to-vehicle transforms, from `/tf_static` and command-line overrides.
#[derive(Clone, Debug, Default)]
pub struct Extrinsics {
    base_frame: String,
    /// child frame → (parent frame, parent_from_child)
    edges: HashMap<String, (String, Transform)>,
    overrides: HashMap<String, Transform>,
}

impl Extrinsics {
    pub fn new(base_frame: &str) -> Self {
        Self {
            base_frame: base_frame.to_string(),
            ..Self::default()
        }
    }

    pub fn base_frame(&self) -> &str {
        &self.base_frame
    }

    /// Every frame with a known way to the base frame, sorted.
    pub fn frames(&self) -> Vec<String> {
        let mut frames: Vec<String> = self
            .edges
            .keys()
            .chain(self.overrides.keys())
            .filter(|f| self.lookup(f).is_some())
            .cloned()
            .collect();
        frames.sort();
        frames.dedup();
        frames
    }

    /// Adds static transforms (parent ← child edges of the tf tree).
    pub fn add_static(&mut self, transforms: &[StampedTransform]) {
        for t in transforms {
            self.edges
                .insert(t.child_frame.clone(), (t.parent_frame.clone(), t.transform));
        }
    }

    /// Replaces whatever the log says for `frame` by `base_from_frame` (calibration experiments).
    pub fn set_override(&mut self, frame: &str, base_from_frame: Transform) {
        self.overrides.insert(frame.to_string(), base_from_frame);
    }

    /// `base_from_frame`, walking the tf tree up to the base frame.
    pub fn lookup(&self, frame: &str) -> Option<Transform> {
        if let Some(t) = self.overrides.get(frame) {
            return Some(*t);
        }
        let mut current = frame;
        let mut total = Transform::IDENTITY;
        // A tf tree deeper than this is a cycle.
        for _ in 0..32 {
            if current == self.base_frame {
                return Some(total);
            }
            let (parent, parent_from_child) = self.edges.get(current)?;
            total = parent_from_child.compose(&total);
            current = parent;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrinsics_walk_the_tree_and_overrides_win() {
        let mut e = Extrinsics::new("base_link");
        e.add_static(&[
            StampedTransform {
                stamp_ns: 0,
                parent_frame: "base_link".into(),
                child_frame: "mount".into(),
                transform: Transform::from_xyz_rpy([1.0, 0.0, 0.0], 0.0, 0.0, 0.0),
            },
            StampedTransform {
                stamp_ns: 0,
                parent_frame: "mount".into(),
                child_frame: "lidar".into(),
                transform: Transform::from_xyz_rpy([0.0, 0.0, 2.0], 0.0, 0.0, 0.0),
            },
        ]);
        assert_eq!(e.lookup("lidar").unwrap().translation, [1.0, 0.0, 2.0]);
        assert!(e.lookup("camera").is_none());
        e.set_override("lidar", Transform::IDENTITY);
        assert_eq!(e.lookup("lidar"), Some(Transform::IDENTITY));
    }
}
