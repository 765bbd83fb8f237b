//! Integration tests: one binary that starts the real server on port 0 and talks HTTP.

mod helpers;

mod auth;
mod bad_input;
mod cli;
mod copy_store;
mod crash;
mod crash_jobs;
mod deploy;
mod download;
mod estimate;
mod estimate_job;
mod interop;
mod job_retry;
mod jobs;
mod motions;
mod resources;
mod s3;
mod search;
mod synth;
mod tus;
mod ui;
mod webhooks;
