//! The parametric body: T-pose mesh, skinning and capsule proxy (being built).
