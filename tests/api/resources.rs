//! resources tests.
