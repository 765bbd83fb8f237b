//! tus tests.
