//! Integration tests: one binary that starts the real server on port 0 and talks HTTP.

mod helpers;

mod auth;
mod bad_input;
mod cli;
mod crash;
mod crash_jobs;
mod interop;
mod jobs;
mod resources;
mod tus;
