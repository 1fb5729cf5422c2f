//! The executor's outlier rejection (README, operations: "an outcome far off any push is not
//! learned from"): a push whose observed outcome is far from anything a push does (a box
//! knocked, a frame read badly) leaves every box's learned model exactly as it was, while an
//! ordinary push changes the pushed box's model (so the comparison can fail).
//!
//! The world is the Coulomb reference (each box its own friction, the simulator's support
//! grid, the pusher landing where the planned path puts it on the true box), and, after one
//! chosen push, the box is knocked: moved and turned by far more than any push of the plan.
//! A second world holds one box still for its first pushes: an outlier push is not pushed
//! again.

mod common;
#[path = "common/coulomb_world.rs"]
#[allow(dead_code)] // this test uses its push only
mod coulomb_world;
use common::three_boxes;
use coulomb_world::coulomb_push;

use slp_hal::PlanarPose;
use slp_planner::{
    Annulus, CoulombModel, ExecConfig, ExecEvent, ExecModel, Executor, Layout, LearnedFriction,
    LearnedViscous, Learning, Phase, PlanStep, PushFeedback, Step, World, WorldError,
};

const REACH: Annulus = Annulus {
    inner_m: 0.2,
    outer_m: 0.78,
};

/// The Coulomb reference, observed exactly; after push number `knock_after` the pushed box is
/// knocked by `knock` (x, y, heading).
struct KnockedWorld {
    truth: Vec<PlanarPose>,
    physics: Vec<CoulombModel>,
    sizes: Vec<slp_planner::BoxSize>,
    pushes: usize,
    knock_after: usize,
    knock: [f64; 3],
}

impl KnockedWorld {
    fn new(knock_after: usize, knock: [f64; 3]) -> Self {
        let task = three_boxes();
        Self {
            truth: task.start.clone(),
            physics: [(0.45, 0.4), (0.3, 0.3), (0.6, 0.5)]
                .iter()
                .map(|&(mu, mass_kg)| CoulombModel {
                    mu,
                    mass_kg,
                    layout: Layout::Grid(4),
                })
                .collect(),
            sizes: task.sizes,
            pushes: 0,
            knock_after,
            knock,
        }
    }
}

impl World for KnockedWorld {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        Ok(self.truth.iter().copied().map(Some).collect())
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        let b = step.box_id;
        let out = coulomb_push(&self.physics[b], self.truth[b], self.sizes[b], step)?;
        self.truth[b] = out.pose;
        self.pushes += 1;
        if self.pushes == self.knock_after {
            let p = &mut self.truth[b];
            p.x_m += self.knock[0];
            p.y_m += self.knock[1];
            p.theta_rad += self.knock[2];
        }
        Ok(PushFeedback {
            mean_force_n: Some(out.mean_force_n),
        })
    }
}

/// What one push did to the models: its event's learning, and every box's model just before
/// and just after the learn phase that handled it.
struct Taught<M> {
    push: u32,
    box_id: usize,
    learning: Learning,
    off_plan: bool,
    before: Vec<M>,
    after: Vec<M>,
}

/// Steps a run of `three-boxes` against `world` to its end (at most `max_pushes` pushes),
/// recording [`Taught`] for every push.
fn run_recording<M: ExecModel + Clone>(
    world: &mut KnockedWorld,
    cfg: &ExecConfig,
) -> Vec<Taught<M>> {
    let task = three_boxes();
    let mut exec = Executor::builder(&task, &REACH)
        .config(cfg)
        .model::<M>()
        .build();
    let mut out = Vec::new();
    let mut models_at_learn: Option<(Vec<M>, Vec<M>)> = None;
    loop {
        let learning_now = exec.phase() == Phase::Learn;
        let before = exec.models().to_vec();
        match exec.step(world) {
            Step::Finished => break,
            Step::Moved(_) if learning_now => {
                models_at_learn = Some((before, exec.models().to_vec()));
            }
            Step::Moved(_) => {}
            Step::Progress(p) => {
                if let ExecEvent::Pushed {
                    push,
                    box_id,
                    learning,
                    off_plan,
                    ..
                } = p.event
                {
                    let (before, after) = models_at_learn
                        .take()
                        .expect("a push's event follows its learn phase");
                    out.push(Taught {
                        push,
                        box_id,
                        learning,
                        off_plan,
                        before,
                        after,
                    });
                }
            }
            _ => {}
        }
    }
    out
}

fn cfg() -> ExecConfig {
    ExecConfig {
        max_pushes: 8,
        ..ExecConfig::default()
    }
}

/// The knock: 8 cm sideways and half a turn's fifth (0.6 rad), beyond both outlier gates
/// (0.6 of the pusher's travel; 0.5 rad).
const KNOCK: [f64; 3] = [0.0, 0.08, 0.6];

fn check<M: ExecModel + Clone + PartialEq + std::fmt::Debug>(estimator: &str) {
    let knocked_push = 2;
    let mut world = KnockedWorld::new(knocked_push, KNOCK);
    let mut c = cfg();
    if estimator == "friction" {
        c.estimator = slp_planner::EstimatorKind::Friction;
    }
    let taught = run_recording::<M>(&mut world, &c);
    assert!(
        taught.len() >= 3,
        "{estimator}: only {} pushes; the knock and a push after it are needed",
        taught.len()
    );
    for t in &taught {
        let b = t.box_id;
        if t.push as usize == knocked_push {
            assert!(
                matches!(t.learning, Learning::Outlier),
                "{estimator}: the knocked push {} was {:?}",
                t.push,
                t.learning
            );
            assert_eq!(
                t.before, t.after,
                "{estimator}: the knocked push {} changed the learned models",
                t.push
            );
            assert!(t.off_plan, "{estimator}: the knocked push did not replan");
        } else {
            // An ordinary push, observed exactly: learned, and the pushed box's model moved;
            // the other boxes' models are untouched.
            assert!(
                matches!(t.learning, Learning::Learned),
                "{estimator}: push {} of box {b} was {:?}",
                t.push,
                t.learning
            );
            assert_ne!(
                t.before[b], t.after[b],
                "{estimator}: push {} of box {b} taught its model nothing",
                t.push
            );
            for (i, (x, y)) in t.before.iter().zip(&t.after).enumerate() {
                if i != b {
                    assert_eq!(
                        x, y,
                        "{estimator}: push {} of box {b} changed box {i}",
                        t.push
                    );
                }
            }
        }
    }
}

#[test]
fn a_knocked_push_leaves_every_learned_model_unchanged_and_an_ordinary_one_does_not() {
    check::<LearnedViscous>("rls");
}

#[test]
fn a_knocked_push_is_not_learned_from_by_the_friction_estimator_either() {
    check::<LearnedFriction>("friction");
}

/// The Coulomb reference whose box 0 does not move for its first `stuck` pushes (caught on
/// something, or the pusher misses it where the camera put it); every pusher path pushed is
/// kept.
struct StuckWorld {
    inner: KnockedWorld,
    stuck: usize,
    paths: Vec<(usize, [f64; 2], [f64; 2])>,
}

impl World for StuckWorld {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        self.inner.observe()
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        if let (Some(a), Some(z)) = (step.pusher_path_m.first(), step.pusher_path_m.last()) {
            self.paths.push((step.box_id, *a, *z));
        }
        if step.box_id == 0 && self.stuck > 0 {
            self.stuck -= 1;
            return Ok(PushFeedback { mean_force_n: None });
        }
        self.inner.push(step)
    }
}

/// A push that did not move its box (an outlier: not learned from) is pushed at most once more:
/// with the model unchanged, the planner would plan it again from the same observation, and
/// the same world would answer it the same way until the budget ran out.
#[test]
fn a_push_that_did_not_move_its_box_is_not_pushed_a_third_time() {
    let mut world = StuckWorld {
        inner: KnockedWorld::new(0, [0.0; 3]),
        stuck: 3,
        paths: Vec::new(),
    };
    let task = three_boxes();
    let budget = ExecConfig {
        max_pushes: 40,
        ..ExecConfig::default()
    };
    let mut exec = Executor::builder(&task, &REACH)
        .config(&budget)
        .model::<LearnedViscous>()
        .build();
    let mut outliers = Vec::new();
    loop {
        match exec.step(&mut world) {
            Step::Finished => break,
            Step::Progress(p) => {
                if let ExecEvent::Pushed {
                    push,
                    learning: Learning::Outlier,
                    ..
                } = p.event
                {
                    outliers.push(push as usize - 1);
                }
            }
            _ => {}
        }
    }
    assert!(
        outliers.len() >= 3,
        "the stuck pushes are outliers: {outliers:?}"
    );
    let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 0.005;
    for &k in &outliers {
        let (b, a, z) = world.paths[k];
        let times = world
            .paths
            .iter()
            .filter(|&&(c, a2, z2)| c == b && near(a, a2) && near(z, z2))
            .count();
        assert!(times <= 2, "push {} pushed {times} times", k + 1);
    }
    let report = exec.finish();
    assert!(report.success, "{:?}", report.reason);
}
