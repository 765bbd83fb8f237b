//! keypoints
