//! Prometheus metrics: requests by route and status, latency, upload bytes, blobs, and the
//! job queue (depth by state and kind, job durations by outcome, retries, claim latency).
//!
//! The registry is part of the state (not a global), so several servers in one process
//! (as in the tests) keep separate counts.

use std::sync::Mutex;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;
use store::jobs::{JobKind, JobState};

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RequestLabels {
    pub method: String,
    pub route: String,
    pub status: u16,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RouteLabels {
    pub route: String,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct JobDepthLabels {
    pub state: String,
    pub kind: String,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct JobOutcomeLabels {
    pub kind: String,
    /// `succeeded`, `retried`, `dead`, `failed`, `stopped` (cancelled or lease lost),
    /// `released` (shutdown) or `lost` (the lease was gone when the result came).
    pub outcome: String,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct KindLabels {
    pub kind: String,
}

#[derive(Debug)]
pub struct Metrics {
    registry: Mutex<Registry>,
    pub requests: Family<RequestLabels, Counter>,
    pub latency: Family<RouteLabels, Histogram>,
    pub upload_bytes: Counter,
    pub blobs: Gauge,
    pub blob_bytes: Gauge,
    /// Jobs in the database by state and kind (all processes'), set when scraped.
    pub jobs: Family<JobDepthLabels, Gauge>,
    /// Wall time of each attempt this process ran, by kind and outcome.
    pub job_duration_seconds: Family<JobOutcomeLabels, Histogram>,
    /// Failed attempts this process scheduled for a retry, by kind.
    pub job_retries: Family<KindLabels, Counter>,
    /// Jobs this process's reaper re-queued (or dead-lettered) after their lease expired.
    pub job_leases_expired: Counter,
    /// Latency of claims that returned a job.
    pub job_claim_seconds: Histogram,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("orchesis");
        let requests = Family::<RequestLabels, Counter>::default();
        let latency = Family::<RouteLabels, Histogram>::new_with_constructor(|| {
            Histogram::new(exponential_buckets(0.0005, 2.0, 16))
        });
        let upload_bytes = Counter::default();
        let blobs = Gauge::default();
        let blob_bytes = Gauge::default();
        let jobs = Family::<JobDepthLabels, Gauge>::default();
        // 1 ms to about 15 minutes: noop jobs to pose estimation.
        let job_duration_seconds =
            Family::<JobOutcomeLabels, Histogram>::new_with_constructor(|| {
                Histogram::new(exponential_buckets(0.001, 2.5, 16))
            });
        let job_retries = Family::<KindLabels, Counter>::default();
        let job_leases_expired = Counter::default();
        let job_claim_seconds = Histogram::new(exponential_buckets(0.0001, 2.0, 16));
        registry.register(
            "http_requests",
            "HTTP requests by method, route and status",
            requests.clone(),
        );
        registry.register(
            "http_request_duration_seconds",
            "HTTP request latency by route",
            latency.clone(),
        );
        registry.register(
            "upload_bytes",
            "Bytes received by uploads (tus and PUT)",
            upload_bytes.clone(),
        );
        registry.register("blobs", "Blobs stored", blobs.clone());
        registry.register("blob_bytes", "Bytes stored in blobs", blob_bytes.clone());
        registry.register("jobs", "Jobs in the queue by state and kind", jobs.clone());
        registry.register(
            "job_duration_seconds",
            "Duration of job attempts run by this process, by kind and outcome",
            job_duration_seconds.clone(),
        );
        registry.register(
            "job_retries",
            "Failed job attempts scheduled for a retry by this process, by kind",
            job_retries.clone(),
        );
        registry.register(
            "job_leases_expired",
            "Jobs re-queued by this process because their worker stopped renewing its lease",
            job_leases_expired.clone(),
        );
        registry.register(
            "job_claim_seconds",
            "Latency of job claims that returned a job",
            job_claim_seconds.clone(),
        );
        Self {
            registry: Mutex::new(registry),
            requests,
            latency,
            upload_bytes,
            blobs,
            blob_bytes,
            jobs,
            job_duration_seconds,
            job_retries,
            job_leases_expired,
            job_claim_seconds,
        }
    }
}

impl Metrics {
    /// Sets the queue-depth gauges from `depth` (the store's counts); every state and kind
    /// pair without jobs is set to 0, so a drained queue reads 0 rather than its last count.
    pub fn set_job_depth(&self, depth: &[(JobState, JobKind, i64)]) {
        for state in JobState::ALL {
            for kind in JobKind::ALL {
                let n = depth
                    .iter()
                    .find(|(s, k, _)| *s == state && *k == kind)
                    .map_or(0, |(_, _, n)| *n);
                self.jobs
                    .get_or_create(&JobDepthLabels {
                        state: state.to_string(),
                        kind: kind.to_string(),
                    })
                    .set(n);
            }
        }
    }

    /// The Prometheus text exposition of every metric.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let registry = self
            .registry
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &registry);
        out
    }
}
