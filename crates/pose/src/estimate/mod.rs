//! Markerless multi-view pose estimation: the body model fitted to each frame's observations by an
//! annealed particle filter, frame after frame.
//!
//! - [`params`]: the 30-parameter search space and its body parts;
//! - [`cost`]: the cost `D = a1·D_sil + a2·D_edge + a3·D_topo + a4·D_kp` of a hypothesis;
//! - [`topo`]: the heat-diffusion topology term and its per-body and per-frame data;
//! - [`apf`]: one annealing run (the classic filter's layer loop, with KLD-sampling and early stop);
//! - this module: the tracker — initialisation, the temporal prior, the hierarchical (adaptive) or
//!   all-at-once (classic) search per frame, loss detection and re-initialisation, confidence;
//! - [`settle`]: the tracked frames made into the motion to keep (a rival's revisions, smoothing).
//!
//! Pure compute: observations in, channel frames out; reading takes is the caller's business.
//! Deterministic for a given seed (parallel evaluation changes no result: particles are drawn on
//! one thread, only their costs are computed in parallel).

pub mod apf;
pub mod cost;
pub mod params;
pub mod settle;
pub mod topo;

use geometry::rng::SplitMix64;
use nalgebra::{Point2, Point3, Vector3};

use crate::body::BodyModel;
use crate::skeleton::joint as J;
use apf::{Anneal, Kld, Start, anneal};
use cost::{CostWeights, FrameCost, Scratch, Terms, View, ViewObservation};
use params::{Part, Space};
pub use settle::{MAX_SMOOTHING_FRAMES, SMOOTHING_FRAMES, settle};
use topo::{TopoFrame, TopoModel};

/// How the tracker searches.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrackerOptions {
    /// Seed of every random draw.
    pub seed: u64,
    /// Adaptive search (hierarchical parts, KLD-sampled particle counts, early stop); off gives the
    /// classic fixed annealed particle filter over every parameter at once.
    pub adaptive: bool,
    /// Cost term weights.
    pub weights: CostWeights,
    /// The classic filter's particles per layer.
    pub fixed_particles: usize,
    /// The classic filter's layers.
    pub fixed_layers: usize,
    /// The adaptive filter's first-layer particles per part (but the head).
    pub part_particles: usize,
    /// The same for the head: its three small turns barely change a silhouette, so it gets fewer.
    pub head_particles: usize,
    /// The adaptive filter's most layers per part.
    pub part_layers: usize,
    /// Survival rate α.
    pub alpha: f64,
    /// Silhouette term above which a frame counts as lost and the tracker re-initialises.
    pub lost_silhouette: f64,
    /// Leave the worst view out of the silhouette term (with four or more views): robust to a
    /// prop hiding the performer from one camera.
    pub trim_worst_view: bool,
    /// The adaptive search's facing hypotheses, degrees about the vertical from the predicted
    /// facing: the root and torso are annealed from each and the lowest cost goes on to the
    /// limbs. A turn of 15° a frame outruns one search from the prediction (its yaw step is 8°,
    /// shrinking per layer), and the tracker then locks onto a wrong facing for good.
    pub yaw_hypotheses: Vec<f64>,
    /// The adaptive search's leg exchange: after each frame's search, the legs swapped and both
    /// re-fitted, kept when that costs less (None: off).
    pub leg_exchange: Option<LimbRefit>,
    /// The adaptive search's arm mirroring while tracking: after the leg exchange, each arm put
    /// in the other arm's pose mirrored and re-fitted, kept when that costs less (None: off).
    /// Neither at an initialisation nor while a rival facing is in the running: a body seen from
    /// behind with its arms mirrored casts the same silhouettes, so it would make the wrong
    /// facing as good as the right one (at initialisations, it lost two batch takes that way; in
    /// the rival's frames, a third).
    pub arm_mirror: Option<LimbRefit>,
    /// Frames for which an initialisation's best hypothesis facing the other way is tracked
    /// alongside (0: never). Standing with the arms down, a body seen from a ring of cameras
    /// looks much the same from behind: the two facings' costs are close, and which is lower
    /// at the first frame is largely down to the search's draws. The one that explains the
    /// frames that follow goes on; a tracker locked onto the wrong facing never comes back.
    pub rival_frames: usize,
    /// The rival is kept only while its cost is within this fraction of the estimate's (at
    /// initialisation and every frame after).
    pub rival_margin: f64,
    /// The adaptive search's arm recovery while tracking (None: off): an arm the silhouettes do
    /// not support is searched again from hanging.
    pub arm_recovery: Option<ArmRecovery>,
    /// The adaptive search's arm reach while tracking, after the arm recovery (None: off): each
    /// arm searched again from where the silhouettes hold something the estimate leaves out.
    /// Not while a rival facing is in the running: the rival's path gets no such search, and the
    /// two are compared frame by frame.
    pub arm_reach: Option<ArmReach>,
}

/// How the tracker looks for an arm where the silhouettes say it is ([`TrackerOptions::arm_reach`]).
/// An arm drawn over the body, where every view still shows silhouette, is well supported and
/// costs little, while the performer's arm is out to the side, uncovered. Per view, the observed
/// silhouette's pixels more than `margin_px` from the estimate's are what it leaves out; where
/// they are at least `min_unexplained` of the silhouette in two views or more, the point nearest
/// the rays through their centroids is where something is missing. For each arm, of `samples`
/// poses drawn within its limits, the one whose forearm's middle comes nearest that point (when
/// within `max_start_m`) is searched from (`particles`, `layers`, at the tracking step), and kept
/// when that costs less.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ArmReach {
    /// Share of a view's silhouette the estimate must leave out for the view to count (0–1).
    pub min_unexplained: f64,
    /// Pixels of the silhouette within this many (working) pixels of the estimate's count as
    /// explained.
    pub margin_px: i64,
    /// Arm poses drawn to start the search from.
    pub samples: usize,
    /// No search when the nearest drawn forearm is further than this from the point, metres.
    pub max_start_m: f64,
    /// First-layer particles of the search.
    pub particles: usize,
    /// Most layers of the search.
    pub layers: usize,
}

/// When and how the tracker looks for an arm afresh ([`TrackerOptions::arm_recovery`]): when, at
/// a tracked frame's estimate, the arm's upper-arm and forearm capsules have on average less than
/// `min_support` of their pixels on the observed silhouette (each the median over views; see
/// [`FrameCost::capsule_support`]), the arm is put hanging by the side and searched from there at
/// `scale` times the tracking step, and kept when that costs less. An arm drawn off the performer
/// in most views is lost; searched from where it went wrong (behind the back, say, after a jump's
/// swing) it rarely comes back. The trigger matters: re-searching every arm whenever the frame's
/// silhouette term rose (tried) found arms that cost less and were wrong, and lost batch takes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ArmRecovery {
    /// Mean support of the arm's capsules below which it is searched again (0–1).
    pub min_support: f64,
    /// First-layer particles of the search.
    pub particles: usize,
    /// Most layers of the search.
    pub layers: usize,
    /// First diffusion, times each parameter's tracking σ.
    pub scale: f64,
}

/// How the adaptive search tries a limb somewhere its own search from the prediction cannot get:
/// the legs the other way round ([`TrackerOptions::leg_exchange`]), an arm in the other's pose
/// mirrored ([`TrackerOptions::arm_mirror`]). While the feet pass each other, the silhouettes of
/// a ring of cameras cannot tell which leg is which; a tracker that took the wrong one then stays
/// wrong, since each leg is searched with the other held. On the tuning takes (4 cameras, tracker
/// seeds 1–4), with the defaults, the kick went from 69.7 mm to 33.3 mm MPJPE with the exchange.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LimbRefit {
    /// First-layer particles of each limb's re-fit.
    pub particles: usize,
    /// Most layers of each limb's re-fit.
    pub layers: usize,
    /// Not tried when no parameter would change by this much (degrees): limbs already alike.
    pub min_difference_deg: f64,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            seed: 1,
            adaptive: true,
            weights: CostWeights::default(),
            fixed_particles: 500,
            fixed_layers: 10,
            part_particles: 32,
            head_particles: 16,
            part_layers: 6,
            alpha: 0.5,
            lost_silhouette: 0.30,
            trim_worst_view: true,
            yaw_hypotheses: vec![0.0, 10.0, -10.0],
            leg_exchange: Some(LimbRefit {
                particles: 20,
                layers: 4,
                min_difference_deg: 15.0,
            }),
            arm_mirror: Some(LimbRefit {
                particles: 20,
                layers: 4,
                min_difference_deg: 30.0,
            }),
            rival_frames: 8,
            rival_margin: 0.2,
            arm_recovery: Some(ArmRecovery {
                min_support: 0.7,
                particles: 32,
                layers: 6,
                scale: 3.0,
            }),
            arm_reach: Some(ArmReach {
                min_unexplained: 0.03,
                margin_px: 2,
                samples: 64,
                max_start_m: 0.25,
                particles: 32,
                layers: 6,
            }),
        }
    }
}

/// What the tracker reports for one frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameEstimate {
    /// Channel frame of the body skeleton.
    pub channels: Vec<f64>,
    /// Per joint of the body skeleton, confidence in 0–1.
    pub confidence: Vec<f64>,
    /// Cost evaluations spent on this frame.
    pub evaluations: usize,
    /// The terms at the estimate.
    pub terms: Terms,
    /// The weighted cost at the estimate.
    pub cost: f64,
    /// Whether the frame was (re-)initialised rather than tracked from the last.
    pub initialised: bool,
    /// When the rival took over at this frame: its channel frames for the frames before this one
    /// since the initialisation, oldest first. They replace what was reported for those frames
    /// (see [`settle`]); empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub revises: Vec<Vec<f64>>,
}

/// All that carries over from one frame to the next inside a [`Tracker`]: its generator, the
/// last two frames' parameters (the temporal prior) and, while a rival is in the running, its
/// path and the estimate's since the initialisation.
/// Everything else a tracker holds is made from its body, cameras and options. A tracker given
/// the state another had after frame `k` ([`Tracker::restore`]) estimates frame `k + 1` onwards
/// exactly as that one would have, bit for bit: this is what lets a long estimation stop and
/// resume from a checkpoint.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackerState {
    /// The generator's state ([`SplitMix64::state`]).
    pub rng: u64,
    /// Parameters of the last (at most two) frames, most recent last; empty before the first.
    pub history: Vec<Vec<f64>>,
    /// The opposite-facing hypothesis tracked alongside since the last initialisation, if any.
    #[serde(default)]
    pub rival: Option<Rival>,
}

/// What one frame's search is for, which decides its shape.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Sweep {
    /// Part of an initialisation: always the adaptive search (initialisation is not what the
    /// classic-vs-adaptive comparison measures), first diffusion `scale` × each parameter's σ,
    /// no arm mirror.
    Initial { scale: f64 },
    /// Tracking from the temporal prior: adaptive or classic as the options say, at the tracking
    /// step, with the arm mirror when `mirror_arms` (no rival facing in the running).
    Track { mirror_arms: bool },
}

/// The hypothesis facing the other way that a tracker follows for a few frames after an
/// initialisation (see [`TrackerOptions::rival_frames`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rival {
    /// Its parameters at each frame from the initialisation on, oldest first.
    pub path: Vec<Vec<f64>>,
    /// The estimate's parameters over the same frames: they are what the rival's path replaces
    /// when it takes over, and what comes back if the estimate's old path takes over again.
    pub estimate_path: Vec<Vec<f64>>,
    /// Its costs summed over those frames.
    pub cost: f64,
    /// The estimate's costs summed over the same frames.
    pub estimate_cost: f64,
}

/// A [`TrackerState`] that does not fit the tracker it is given to.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("tracker state does not fit this tracker: {0}")]
pub struct StateMismatch(String);

/// The tracker over one take.
#[derive(Debug)]
pub struct Tracker {
    body: BodyModel,
    views: Vec<View>,
    space: Space,
    options: TrackerOptions,
    topo: Option<TopoModel>,
    rng: SplitMix64,
    /// Parameters of the last two frames (most recent last).
    history: Vec<Vec<f64>>,
    /// The opposite facing, while it is still in the running.
    rival: Option<Rival>,
    /// Index of the root's facing (`root.rz`) in the search space.
    yaw: Option<usize>,
}

impl Tracker {
    /// A tracker of `body` seen by `cameras` (already at the working resolution of the
    /// observations). Computes the body's heat-diffusion data when the topology term is weighted.
    pub fn new(
        body: BodyModel,
        cameras: Vec<vision::Camera>,
        options: TrackerOptions,
    ) -> Result<Tracker, geometry::GeometryError> {
        let topo = if options.weights.topology > 0.0 {
            Some(TopoModel::new(&body)?)
        } else {
            None
        };
        let space = Space::new(&body);
        Ok(Tracker {
            yaw: space.dofs().iter().position(|d| d.name == "root.rz"),
            space,
            views: cameras.into_iter().map(View::new).collect(),
            rng: SplitMix64::new(options.seed ^ 0x0E57_1A7E),
            body,
            options,
            topo,
            history: Vec::new(),
            rival: None,
        })
    }

    /// The body being tracked.
    pub fn body(&self) -> &BodyModel {
        &self.body
    }

    /// The cameras at working resolution.
    pub fn cameras(&self) -> Vec<&vision::Camera> {
        self.views.iter().map(|v| &v.camera).collect()
    }

    /// The search space.
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// What the next frame's estimate depends on besides its observations (see [`TrackerState`]).
    pub fn state(&self) -> TrackerState {
        TrackerState {
            rng: self.rng.state(),
            history: self.history.clone(),
            rival: self.rival.clone(),
        }
    }

    /// Continues from `state`, taken from a tracker of the same body, cameras and options after
    /// some frame: the next [`Tracker::track`] estimates the frame after that one. Refuses a state
    /// of another search space (or more than two frames of history, or a rival's paths longer
    /// than its frames allow or of different lengths) and leaves the tracker as it was.
    pub fn restore(&mut self, state: TrackerState) -> Result<(), StateMismatch> {
        if state.history.len() > 2 {
            return Err(StateMismatch(format!(
                "{} frames of history, at most 2",
                state.history.len()
            )));
        }
        if let Some(r) = &state.rival {
            let most = self.options.rival_frames;
            if r.path.is_empty() || r.path.len() > most || r.path.len() != r.estimate_path.len() {
                return Err(StateMismatch(format!(
                    "a rival's paths of {} and {} frames, where 1 to {most} alike fit",
                    r.path.len(),
                    r.estimate_path.len()
                )));
            }
        }
        let paths = state.rival.iter().flat_map(|r| [&r.path, &r.estimate_path]);
        for history in std::iter::once(&state.history).chain(paths) {
            if let Some(x) = history.iter().find(|x| x.len() != self.space.len()) {
                return Err(StateMismatch(format!(
                    "{} parameters per frame, this body has {}",
                    x.len(),
                    self.space.len()
                )));
            }
        }
        self.rng = SplitMix64::new(state.rng);
        self.history = state.history;
        self.rival = state.rival;
        Ok(())
    }

    /// Estimates the next frame from its observations (one per camera, in camera order) and,
    /// when the topology term is on, the frame's shape.
    pub fn track(
        &mut self,
        observations: &[ViewObservation],
        shape: Option<&TopoFrame>,
    ) -> FrameEstimate {
        let cost = FrameCost {
            body: &self.body,
            views: &self.views,
            observations,
            weights: self.options.weights,
            topology: self.topo.as_ref().zip(shape),
            trim_worst_view: self.options.trim_worst_view,
        };
        let mut evaluations = 0;
        let mut initialised = false;
        // The generator is taken out for the frame, so that the searches can borrow `self`.
        let mut rng = self.rng.clone();
        let (mut x, mut c) = match self.history.last() {
            None => {
                initialised = true;
                let (best, rival) = self.initialise(&cost, &mut rng, &mut evaluations);
                self.rival = rival;
                best
            }
            Some(_) => {
                // The arm mirror waits until no rival facing is in the running: with the arms
                // mirrored, the facing the other way explains the frames as well.
                let mirror_arms = self.rival.is_none();
                let history = &self.history;
                self.track_from(history, mirror_arms, &cost, &mut rng, &mut evaluations)
            }
        };
        let mut terms = terms_of(&self.space, &cost, &x);
        if let Some(recovery) = self
            .options
            .arm_recovery
            .filter(|_| !initialised && self.options.adaptive)
        {
            let (y, cy) = self.recover_arms(&cost, &x, c, recovery, &mut rng, &mut evaluations);
            if cy < c {
                (x, c) = (y, cy);
                terms = terms_of(&self.space, &cost, &x);
            }
        }
        if let Some(reach) = self
            .options
            .arm_reach
            .filter(|_| !initialised && self.options.adaptive && self.rival.is_none())
            && let Some(better) = self.reach_arms(&cost, &x, c, reach, &mut rng, &mut evaluations)
        {
            (x, c) = better;
            terms = terms_of(&self.space, &cost, &x);
        }
        if !initialised && terms.silhouette > self.options.lost_silhouette {
            // Lost: search again from the observations alone, and keep whichever is better.
            let ((y, cy), rival) = self.initialise(&cost, &mut rng, &mut evaluations);
            if cy < c {
                (x, c) = (y, cy);
                terms = terms_of(&self.space, &cost, &x);
                initialised = true;
                self.rival = rival;
            }
        }
        let mut revises = Vec::new();
        if let Some(mut rival) = self.rival.take_if(|_| !initialised) {
            // The rival tracked through this frame too; whichever explains it better is the
            // estimate from here on, and its path revises the frames since the initialisation.
            let (mut y, mut cy) =
                self.track_from(&rival.path, false, &cost, &mut rng, &mut evaluations);
            rival.cost += cy;
            rival.estimate_cost += c;
            // Summed since the initialisation: a single frame's costs are too close to call.
            // (Asking the rival for a lead of 2 % lost a batch take and saved none.)
            if rival.cost < rival.estimate_cost {
                std::mem::swap(&mut rival.path, &mut rival.estimate_path);
                std::mem::swap(&mut rival.cost, &mut rival.estimate_cost);
                std::mem::swap(&mut x, &mut y);
                std::mem::swap(&mut c, &mut cy);
                terms = terms_of(&self.space, &cost, &x);
                let tail = rival.estimate_path.len().saturating_sub(2);
                self.history = rival.estimate_path[tail..].to_vec();
                revises = rival
                    .estimate_path
                    .iter()
                    .map(|p| {
                        let mut channels = Vec::new();
                        self.space.to_frame(p, &mut channels);
                        channels
                    })
                    .collect();
            }
            rival.path.push(y);
            rival.estimate_path.push(x.clone());
            // The paths hold the initialisation's frame and every frame tracked since.
            if rival.path.len() <= self.options.rival_frames
                && rival.cost <= rival.estimate_cost * (1.0 + self.options.rival_margin)
            {
                self.rival = Some(rival);
            }
        }
        self.rng = rng;
        let confidence = self.confidence(&cost, &x, &terms);
        push_frame(&mut self.history, x.clone());
        let mut channels = Vec::new();
        self.space.to_frame(&x, &mut channels);
        FrameEstimate {
            channels,
            confidence,
            evaluations,
            terms,
            cost: c,
            initialised,
            revises,
        }
    }

    /// One frame tracked on from `history` (the estimate's or the rival's): the tracking search
    /// from the temporal prior, with the arm mirror when `mirror_arms`.
    fn track_from(
        &self,
        history: &[Vec<f64>],
        mirror_arms: bool,
        cost: &FrameCost<'_>,
        rng: &mut SplitMix64,
        evaluations: &mut usize,
    ) -> (Vec<f64>, f64) {
        let predicted = self.predict(history);
        self.search(
            cost,
            &predicted,
            Sweep::Track { mirror_arms },
            rng,
            evaluations,
        )
    }

    /// The temporal prior: constant velocity, damped by half. (Carrying the pelvis's velocity in
    /// full, with twice the yaw step, was tried: 64 mm instead of 40 on the tuning take.)
    fn predict(&self, history: &[Vec<f64>]) -> Vec<f64> {
        let last = &history[history.len() - 1];
        let mut x = last.clone();
        if history.len() >= 2 {
            let prev = &history[history.len() - 2];
            for (i, v) in x.iter_mut().enumerate() {
                *v += 0.5 * (last[i] - prev[i]);
            }
        }
        self.space.clamp(&mut x);
        x
    }

    /// One frame's search from `start`, shaped by what it is for (`sweep`).
    fn search(
        &self,
        cost: &FrameCost<'_>,
        start: &[f64],
        sweep: Sweep,
        rng: &mut SplitMix64,
        evaluations: &mut usize,
    ) -> (Vec<f64>, f64) {
        let (scale, adaptive, mirror_arms) = match sweep {
            Sweep::Initial { scale } => (scale, true, false),
            Sweep::Track { mirror_arms } => (1.0, self.options.adaptive, mirror_arms),
        };
        let space = &self.space;
        let sigma_of = |dims: &[usize], s: f64| -> Vec<f64> {
            dims.iter().map(|&d| space.dofs()[d].sigma * s).collect()
        };
        let no_key = |_: &[f64]| Vec::new();
        if !adaptive {
            let dims: Vec<usize> = (0..space.len()).collect();
            let sigma = sigma_of(&dims, scale);
            let floor = sigma_of(&dims, 0.02);
            let shape = Anneal {
                particles: self.options.fixed_particles,
                layers: self.options.fixed_layers,
                alpha: self.options.alpha,
                min_improvement: None,
                kld: None,
            };
            let from = Start {
                x: start,
                cost: None,
            };
            let r = anneal(
                space, cost, from, &dims, &sigma, &floor, &shape, rng, &no_key,
            );
            *evaluations += r.evaluations;
            return (r.best, r.best_cost);
        }
        let mut x = start.to_vec();
        let mut c = f64::INFINITY;
        for part in Part::ALL {
            // Facing hypotheses for the root and torso at tracking scale (the wide first search
            // of an initialisation tries its own facings).
            let hypotheses = &self.options.yaw_hypotheses;
            let offsets: &[f64] = if part == Part::Torso && scale <= 1.0 && !hypotheses.is_empty() {
                hypotheses
            } else {
                &[0.0]
            };
            let particles = if part == Part::Head {
                self.options.head_particles
            } else {
                self.options.part_particles
            };
            let mut best: Option<apf::Annealed> = None;
            for &off in offsets {
                let mut from = x.clone();
                if let Some(yaw) = self.yaw {
                    from[yaw] += off;
                }
                space.clamp(&mut from);
                // The previous part's best is where this one starts: its cost is known.
                let known = (c.is_finite() && from == x).then_some(c);
                let r = self.anneal_part(
                    cost,
                    Start {
                        x: &from,
                        cost: known,
                    },
                    part,
                    scale,
                    particles,
                    self.options.part_layers,
                    rng,
                );
                *evaluations += r.evaluations;
                if best.as_ref().is_none_or(|b| r.best_cost < b.best_cost) {
                    best = Some(r);
                }
            }
            let r = best.expect("one hypothesis at least");
            x = r.best;
            c = r.best_cost;
        }
        if let Some(exchange) = self.options.leg_exchange.filter(|_| scale <= 1.0) {
            // The legs exchanged and both re-fitted: a search from the estimate cannot get there
            // (each leg is searched with the other fixed), and once the feet have passed each
            // other with the wrong leg forward, the silhouettes keep it wrong.
            let swapped = space.exchange_legs(&x);
            if max_difference(&x, &swapped) >= exchange.min_difference_deg {
                let mut y = swapped;
                let mut cy = f64::INFINITY;
                for part in [Part::LeftLeg, Part::RightLeg] {
                    let r = self.anneal_part(
                        cost,
                        Start {
                            x: &y,
                            cost: cy.is_finite().then_some(cy),
                        },
                        part,
                        scale,
                        exchange.particles,
                        exchange.layers,
                        rng,
                    );
                    *evaluations += r.evaluations;
                    y = r.best;
                    cy = r.best_cost;
                }
                if cy < c {
                    (x, c) = (y, cy);
                }
            }
        }
        if let Some(mirror) = self
            .options
            .arm_mirror
            .filter(|_| mirror_arms && scale <= 1.0)
        {
            // Each arm in the other's pose, mirrored, and re-fitted. Arms moving in mirror image
            // (a jump's swing, a bow's arms) are common in dance; an arm the tracker lost, searched
            // from where it went wrong, rarely comes back on its own.
            for (from, to) in [
                (Part::LeftArm, Part::RightArm),
                (Part::RightArm, Part::LeftArm),
            ] {
                let y = space.mirror_onto(&x, from, to);
                if max_difference(&x, &y) >= mirror.min_difference_deg {
                    let from = Start { x: &y, cost: None };
                    let r = self.anneal_part(
                        cost,
                        from,
                        to,
                        scale,
                        mirror.particles,
                        mirror.layers,
                        rng,
                    );
                    *evaluations += r.evaluations;
                    if r.best_cost < c {
                        (x, c) = (r.best, r.best_cost);
                    }
                }
            }
        }
        (x, c)
    }

    /// Each arm of `x` (cost `c`) the silhouettes do not support searched again from hanging
    /// (see [`ArmRecovery`]); returns the best found, `x` itself when nothing cost less.
    fn recover_arms(
        &self,
        cost: &FrameCost<'_>,
        x: &[f64],
        c: f64,
        recovery: ArmRecovery,
        rng: &mut SplitMix64,
        evaluations: &mut usize,
    ) -> (Vec<f64>, f64) {
        let mut s = Scratch::default();
        self.space.to_frame(x, &mut s.frame);
        let support = cost.capsule_support(&mut s);
        let (mut x, mut c) = (x.to_vec(), c);
        for (part, bones) in [
            (Part::LeftArm, [J::LEFT_ARM, J::LEFT_FORE_ARM]),
            (Part::RightArm, [J::RIGHT_ARM, J::RIGHT_FORE_ARM]),
        ] {
            if self
                .support_of(&support, &bones)
                .is_none_or(|v| v >= recovery.min_support)
            {
                continue;
            }
            let mut from = x.clone();
            self.hang_arm(&mut from, part);
            let r = self.anneal_part(
                cost,
                Start {
                    x: &from,
                    cost: None,
                },
                part,
                recovery.scale,
                recovery.particles,
                recovery.layers,
                rng,
            );
            *evaluations += r.evaluations;
            if r.best_cost < c {
                (x, c) = (r.best, r.best_cost);
            }
        }
        (x, c)
    }

    /// Where the observed silhouettes hold something the estimate `x` leaves out (see
    /// [`ArmReach`]), None unless two views or more say so.
    fn unexplained_point(
        &self,
        cost: &FrameCost<'_>,
        x: &[f64],
        reach: ArmReach,
    ) -> Option<Point3<f64>> {
        let mut s = Scratch::default();
        self.space.to_frame(x, &mut s.frame);
        let sk = self.body.skeleton();
        sk.forward_kinematics_into(&s.frame, &mut s.fk);
        let mut caps = Vec::new();
        self.body.proxy_into(&s.fk, &mut caps);
        let mut mask = vision::raster::Mask::default();
        let mut rays = Vec::new();
        for (view, obs) in self.views.iter().zip(cost.observations) {
            if vision::raster::capsule_silhouette_box_into(
                &view.camera,
                &view.rays,
                &caps,
                &mut mask,
            )
            .is_err()
            {
                continue;
            }
            let (w, h) = (mask.width() as i64, mask.height() as i64);
            let m = mask.data();
            let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
            for &(i, _) in &obs.inside {
                let (px, py) = (i as i64 % w, i as i64 / w);
                let r = reach.margin_px;
                let near = (-r..=r).any(|dy| {
                    (-r..=r).any(|dx| {
                        let (qx, qy) = (px + dx, py + dy);
                        qx >= 0 && qy >= 0 && qx < w && qy < h && m[(qy * w + qx) as usize] != 0
                    })
                });
                if !near {
                    sx += px as f64;
                    sy += py as f64;
                    n += 1;
                }
            }
            if n == 0 || (n as f64) < reach.min_unexplained * obs.inside.len() as f64 {
                continue;
            }
            let n = n as f64;
            rays.push(view.camera.pixel_ray_world(Point2::new(sx / n, sy / n)));
        }
        nearest_to_rays(&rays)
    }

    /// Each arm of `x` (cost `c`) searched again from where the silhouettes hold something `x`
    /// leaves out (see [`ArmReach`]); returns the pose with the arm found when one replaced `x`'s.
    fn reach_arms(
        &self,
        cost: &FrameCost<'_>,
        x: &[f64],
        c: f64,
        reach: ArmReach,
        rng: &mut SplitMix64,
        evaluations: &mut usize,
    ) -> Option<(Vec<f64>, f64)> {
        let target = self.unexplained_point(cost, x, reach)?;
        let sk = self.body.skeleton();
        let (mut best, mut bc) = (x.to_vec(), c);
        let mut replaced = false;
        let (mut frame, mut fk) = (Vec::new(), Vec::new());
        for part in [Part::LeftArm, Part::RightArm] {
            let dims = self.space.of_part(part);
            let hand = part.end_joint();
            let elbow = if part == Part::LeftArm {
                J::LEFT_FORE_ARM
            } else {
                J::RIGHT_FORE_ARM
            };
            let mut start: Option<(f64, Vec<f64>)> = None;
            for _ in 0..reach.samples {
                let mut y = best.clone();
                for &d in &dims {
                    let dof = &self.space.dofs()[d];
                    y[d] = rng.uniform(dof.lo, dof.hi);
                }
                self.space.to_frame(&y, &mut frame);
                sk.forward_kinematics_into(&frame, &mut fk);
                let mid = 0.5 * (fk[hand].translation.vector + fk[elbow].translation.vector);
                let e = (mid - target.coords).norm();
                if start.as_ref().is_none_or(|(b, _)| e < *b) {
                    start = Some((e, y));
                }
            }
            let Some((e, y)) = start else { continue };
            if e > reach.max_start_m {
                continue;
            }
            let r = self.anneal_part(
                cost,
                Start { x: &y, cost: None },
                part,
                1.0,
                reach.particles,
                reach.layers,
                rng,
            );
            *evaluations += r.evaluations;
            if r.best_cost < bc {
                (best, bc) = (r.best, r.best_cost);
                replaced = true;
            }
        }
        replaced.then_some((best, bc))
    }

    /// The mean [`FrameCost::capsule_support`] of the capsules of `bones` (capsules by the joint
    /// whose bone they model), None when no view sees any of them.
    fn support_of(&self, support: &[Option<f64>], bones: &[usize]) -> Option<f64> {
        let shares: Vec<f64> = self
            .body
            .proxy_spec()
            .iter()
            .zip(support)
            .filter(|(c, _)| bones.contains(&c.joint))
            .filter_map(|(_, s)| *s)
            .collect();
        (!shares.is_empty()).then(|| shares.iter().sum::<f64>() / shares.len() as f64)
    }

    /// Arm `part` of `x` hanging by the side (the shoulder lowered 80°), the elbow straight.
    fn hang_arm(&self, x: &mut [f64], part: Part) {
        let (shoulder, angle) = match part {
            Part::LeftArm => ("left_shoulder.y", 80.0),
            Part::RightArm => ("right_shoulder.y", -80.0),
            _ => return,
        };
        for d in self.space.of_part(part) {
            x[d] = if self.space.dofs()[d].name == shoulder {
                angle
            } else {
                0.0
            };
        }
        self.space.clamp(x);
    }

    /// One adaptive annealing run over the parameters of `part` from `from`: `particles` in the
    /// first layer, KLD-sampled from half to three times that after, at most `layers` layers,
    /// stopping early once a layer improves the cost by less than half a percent.
    #[allow(clippy::too_many_arguments)]
    fn anneal_part(
        &self,
        cost: &FrameCost<'_>,
        from: Start<'_>,
        part: Part,
        scale: f64,
        particles: usize,
        layers: usize,
        rng: &mut SplitMix64,
    ) -> apf::Annealed {
        let space = &self.space;
        let sk = self.body.skeleton();
        let dims = space.of_part(part);
        let sigma: Vec<f64> = dims
            .iter()
            .map(|&d| space.dofs()[d].sigma * scale)
            .collect();
        let floor: Vec<f64> = dims.iter().map(|&d| space.dofs()[d].sigma * 0.02).collect();
        let end = part.end_joint();
        let kld = Kld {
            epsilon: 0.05,
            z: 2.33,
            n_min: particles / 2,
            n_max: particles * 3,
            bin_m: 0.05,
        };
        let key = |p: &[f64]| {
            let mut s = Scratch::default();
            space.to_frame(p, &mut s.frame);
            sk.forward_kinematics_into(&s.frame, &mut s.fk);
            let e = s.fk[end].translation.vector;
            let r = s.fk[J::HIPS].translation.vector;
            [e.x, e.y, e.z, r.x, r.y, r.z]
                .iter()
                .map(|v| (v / kld.bin_m).floor() as i64)
                .collect()
        };
        let shape = Anneal {
            particles,
            layers,
            alpha: self.options.alpha,
            min_improvement: Some(0.005),
            kld: Some(kld),
        };
        anneal(space, cost, from, &dims, &sigma, &floor, &shape, rng, &key)
    }

    /// Finds the body from the observations alone: its position from the silhouettes' centroid
    /// rays, its facing by trying eight directions, each refined by a wide search and a scan of
    /// the facing. Returns the best hypothesis and, when one facing the other way comes close,
    /// that one as the rival to track alongside.
    fn initialise(
        &self,
        cost: &FrameCost<'_>,
        rng: &mut SplitMix64,
        evaluations: &mut usize,
    ) -> ((Vec<f64>, f64), Option<Rival>) {
        let centre = silhouette_centre_of(&self.cameras(), cost.observations);
        let rest = self.body.skeleton().rest_positions()[J::HIPS];
        let mut base = self.space.rest();
        if let Some(c) = centre {
            base[0] = c.x - rest.x;
            base[1] = c.y - rest.y;
        }
        // Arms hanging, the way most phrases start and end.
        self.hang_arm(&mut base, Part::LeftArm);
        self.hang_arm(&mut base, Part::RightArm);
        let Some(yaw) = self.yaw else {
            return (
                self.search(cost, &base, Sweep::Initial { scale: 3.0 }, rng, evaluations),
                None,
            );
        };
        // The facing first scanned in 5° steps all round, the pose held: each of the eight
        // directions starts from the best facing within 20° of it.
        let scan: Vec<Vec<f64>> = (0..72)
            .map(|i| {
                let mut x = base.clone();
                x[yaw] = f64::from(i) * 5.0 - 20.0;
                x
            })
            .collect();
        let scanned = apf::evaluate(&self.space, cost, &scan);
        *evaluations += scanned.len();
        // Every hypothesis gets the adaptive search, twice, at three times the tracking step and at
        // it: initialisation is not what the classic-vs-adaptive comparison measures. (Only the
        // wide search for all eight, and the second for the best two, cost the bow 17 mm.)
        let mut found: Vec<(Vec<f64>, f64)> = (0..8)
            .map(|k| {
                let i = (9 * k..9 * k + 9)
                    .min_by(|&a, &b| scanned[a].total_cmp(&scanned[b]))
                    .expect("nine facings a direction");
                let (y, _) = self.search(
                    cost,
                    &scan[i],
                    Sweep::Initial { scale: 3.0 },
                    rng,
                    evaluations,
                );
                let (y, c) = self.search(cost, &y, Sweep::Initial { scale: 1.0 }, rng, evaluations);
                self.scan_facing(cost, y, c, evaluations)
            })
            .collect();
        found.sort_by(|a, b| a.1.total_cmp(&b.1));
        let facing_apart = |a: &[f64], b: &[f64]| {
            let d = (a[yaw] - b[yaw]).rem_euclid(360.0);
            d.min(360.0 - d) > 120.0
        };
        // The best and the best facing the other way (when not far behind) are refined again.
        let margin = 1.0 + self.options.rival_margin;
        let opposite = found
            .iter()
            .skip(1)
            .find(|h| facing_apart(&h.0, &found[0].0))
            .filter(|h| self.options.rival_frames > 0 && h.1 <= found[0].1 * margin * margin)
            .cloned();
        let mut refine = |(x, _): (Vec<f64>, f64)| {
            let (y, c) = self.search(cost, &x, Sweep::Initial { scale: 1.0 }, rng, evaluations);
            self.scan_facing(cost, y, c, evaluations)
        };
        let mut best = refine(found.swap_remove(0));
        let Some(mut other) = opposite.map(&mut refine) else {
            return (best, None);
        };
        if other.1 < best.1 {
            std::mem::swap(&mut best, &mut other);
        }
        let rival = (other.1 <= best.1 * margin).then(|| Rival {
            path: vec![other.0],
            estimate_path: vec![best.0.clone()],
            cost: other.1,
            estimate_cost: best.1,
        });
        (best, rival)
    }

    /// The facing of `x` (cost `c`) scanned over ±20° in 4° steps, then ±3° in 1° steps, all else
    /// held: the searches refine the facing poorly, as it is one of the torso's many parameters
    /// (on the batch takes lost at their first frame, they left the right facing 8–17° out, and
    /// its cost above the opposite facing's).
    fn scan_facing(
        &self,
        cost: &FrameCost<'_>,
        x: Vec<f64>,
        c: f64,
        evaluations: &mut usize,
    ) -> (Vec<f64>, f64) {
        let Some(yaw) = self.yaw else {
            return (x, c);
        };
        let (mut x, mut c) = (x, c);
        for (span, step) in [(5, 4.0), (3, 1.0)] {
            let candidates: Vec<Vec<f64>> = (-span..=span)
                .filter(|&i| i != 0)
                .map(|i| {
                    let mut y = x.clone();
                    y[yaw] += f64::from(i) * step;
                    y
                })
                .collect();
            let costs = apf::evaluate(&self.space, cost, &candidates);
            *evaluations += costs.len();
            for (y, cy) in candidates.into_iter().zip(costs) {
                if cy < c {
                    (x, c) = (y, cy);
                }
            }
        }
        (x, c)
    }

    /// Confidence per joint in 0–1: how well the estimate explains the frame's silhouettes (its
    /// silhouette term against the loss threshold) times how well they support the bone that
    /// places the joint ([`FrameCost::capsule_support`] of that bone's capsules, their mean): the
    /// wrist's is the forearm's, the knee's the thigh's, the root's the pelvis's. A joint whose
    /// bone has no capsule (the shoulder's, on the clavicle) takes its parent's.
    fn confidence(&self, cost: &FrameCost<'_>, x: &[f64], terms: &Terms) -> Vec<f64> {
        let fit = (1.0 - terms.silhouette / self.options.lost_silhouette).clamp(0.0, 1.0);
        let mut s = Scratch::default();
        self.space.to_frame(x, &mut s.frame);
        let support = cost.capsule_support(&mut s);
        let joints = self.body.skeleton().joints();
        let mut out: Vec<f64> = Vec::with_capacity(joints.len());
        for (j, joint) in joints.iter().enumerate() {
            let bone = joint.parent.unwrap_or(j);
            // Parents precede their children, so a parent's confidence is already in `out`.
            let c = match self.support_of(&support, &[bone]) {
                Some(v) => fit * v,
                None => joint.parent.map_or(fit, |p| out[p]),
            };
            out.push(c);
        }
        out
    }
}

/// The largest difference between two parameter vectors (degrees, where only angles differ).
fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// Appends a frame's parameters to a history of the last two.
fn push_frame(history: &mut Vec<Vec<f64>>, x: Vec<f64>) {
    history.push(x);
    if history.len() > 2 {
        history.remove(0);
    }
}

/// The terms at parameters `x`.
fn terms_of(space: &Space, cost: &FrameCost<'_>, x: &[f64]) -> Terms {
    let mut s = Scratch::default();
    space.to_frame(x, &mut s.frame);
    cost.terms(&mut s)
}

/// A silhouette as the row-major indices of its pixels: a view's working-resolution observation,
/// or a full-resolution foreground mask (where the height is measured, four times finer).
pub trait SilhouettePixels {
    /// Indices (`y · width + x`) of the pixels inside, in increasing order.
    fn inside_indices(&self) -> impl Iterator<Item = usize> + '_;
}

impl SilhouettePixels for ViewObservation {
    fn inside_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.inside.iter().map(|&(i, _)| i as usize)
    }
}

impl SilhouettePixels for vision::raster::Mask {
    fn inside_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.data()
            .iter()
            .enumerate()
            .filter(|&(_, &v)| v != 0)
            .map(|(i, _)| i)
    }
}

/// The point closest to every view's ray through its silhouette's centroid (roughly the body's
/// centre of volume), or None with fewer than two non-empty silhouettes. Each silhouette is at
/// its camera's image size.
pub fn silhouette_centre_of<C: std::borrow::Borrow<vision::Camera>, S: SilhouettePixels>(
    cameras: &[C],
    silhouettes: &[S],
) -> Option<Point3<f64>> {
    let mut rays = Vec::new();
    for (cam, o) in cameras.iter().zip(silhouettes) {
        let cam = cam.borrow();
        let w = cam.width as usize;
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for i in o.inside_indices() {
            sx += (i % w) as f64;
            sy += (i / w) as f64;
            n += 1;
        }
        if n == 0 {
            continue;
        }
        let n = n as f64;
        rays.push(cam.pixel_ray_world(Point2::new(sx / n, sy / n)));
    }
    nearest_to_rays(&rays)
}

/// The point nearest, in the least-squares sense, to every ray (origin, unit direction), or None
/// with fewer than two (or all parallel).
fn nearest_to_rays(rays: &[(Point3<f64>, nalgebra::Unit<Vector3<f64>>)]) -> Option<Point3<f64>> {
    if rays.len() < 2 {
        return None;
    }
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = Vector3::<f64>::zeros();
    for (origin, dir) in rays {
        let d = dir.into_inner();
        let p = nalgebra::Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * origin.coords;
    }
    a.try_inverse().map(|inv| Point3::from(inv * b))
}

/// The performer's height from one frame's silhouettes (each at its camera's image size): in
/// each view, the ray through the top of the silhouette, where it passes the vertical through the
/// body's centre; the median over views. Meaningful when the performer stands upright with the
/// arms below the head. A pixel's footprint bounds the precision: about 27 mm at 4 m for a
/// 160×120 image of a 60° lens, a quarter of that at 640×480.
pub fn silhouette_height<S: SilhouettePixels>(
    cameras: &[vision::Camera],
    silhouettes: &[S],
) -> Option<f64> {
    let centre = silhouette_centre_of(cameras, silhouettes)?;
    let mut tops: Vec<f64> = cameras
        .iter()
        .zip(silhouettes)
        .filter_map(|(cam, o)| {
            let w = cam.width as usize;
            // Indices increase row by row: the first row's pixels come first.
            let mut pixels = o.inside_indices().peekable();
            let top_row = *pixels.peek()? / w;
            let xs: Vec<usize> = pixels
                .take_while(|i| i / w == top_row)
                .map(|i| i % w)
                .collect();
            let x = xs.iter().sum::<usize>() as f64 / xs.len() as f64;
            // The silhouette's top edge is half a pixel above the top pixel's centre.
            let (o, d) = cam.pixel_ray_world(Point2::new(x, top_row as f64 - 0.5));
            let d = d.into_inner();
            let dxy = nalgebra::Vector2::new(d.x, d.y);
            if dxy.norm_squared() < 1e-12 {
                return None;
            }
            let rel = nalgebra::Vector2::new(centre.x - o.x, centre.y - o.y);
            let s = rel.dot(&dxy) / dxy.norm_squared();
            Some(o.z + s * d.z)
        })
        .collect();
    if tops.is_empty() {
        return None;
    }
    tops.sort_by(f64::total_cmp);
    Some(tops[tops.len() / 2])
}

#[cfg(test)]
mod tests;
