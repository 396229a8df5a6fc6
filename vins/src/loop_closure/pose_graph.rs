//! The global estimator: VINS-Mono's 4-DOF pose graph (`PoseGraph::optimize4DoF`).
//!
//! Every keyframe leaving the sliding window enters with its VIO pose `T_wb = (q_wb, p_wb)`
//! and the segment (VIO run between failure resets) it belongs to. Its state is the 4-DOF
//! block `[x, y, z, ψ]` (world position, yaw); roll and pitch stay those of VIO (gravity makes
//! them observable there). Edges ([`factors::pose_graph::FourDofEdge`]):
//!
//! * sequential: from keyframe `j` to each of its `sequential_edges` predecessors `i` of the
//!   same segment, the VIO relative pose `p̃_ij = R_wiᵀ (p_wj − p_wi)`, `ψ̃_ij = ψ_j − ψ_i`;
//! * loop: a verified `T_ij` (older `i`, newer `j`, body frames): `p̃_ij = t_ij`,
//!   `ψ̃_ij = ψ(R_wi R_ij) − ψ(R_wi)`, Huber loss, yaw weight `loop_yaw_weight`.
//!
//! The gauge: the first keyframe of every connected group of segments is held constant.
//! A loop between two groups first moves the newer group rigidly (yaw + translation) onto the
//! loop measurement, then merges them.
//!
//! Drift: for a segment whose last optimised keyframe has VIO yaw/position `ψ_v, p_v` and
//! optimised `ψ_o, p_o`, `δψ = ψ_o − ψ_v`, `δp = p_o − R_z(δψ) p_v`; the corrected live pose
//! is `p = R_z(δψ) p_wb + δp`, `q = R_z(δψ) q_wb` ([`Drift::apply`]). Keyframes added since
//! the last solve are placed with their segment's drift.
//!
//! [`PoseGraphWorker`] runs the optimisation on its own thread (commands and results over
//! channels): the caller never waits.

use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;
use std::time::Instant;

use factorgraph::lie::{rotation_from_rpy, rpy_from_quaternion, wrap_angle, Se3};
use factorgraph::Problem;
use factors::pose_graph::FourDofEdge;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::LoopClosureError;

/// Options of the pose graph (VINS-Mono's values unless said).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PoseGraphOptions {
    /// Sequential edges from each keyframe to its predecessors (VINS-Mono: 5).
    pub sequential_edges: usize,
    /// Huber scale of loop edges (VINS-Mono: 0.1).
    pub loop_huber: f64,
    /// Weight of the yaw residual of loop edges (VINS-Mono: 1/10 of translation).
    pub loop_yaw_weight: f64,
    /// Weight of the yaw residual of sequential edges.
    pub sequential_yaw_weight: f64,
    /// Levenberg–Marquardt iterations per update (VINS-Mono: 5).
    pub max_iterations: usize,
    /// Solver threads (1 keeps the background solve off the other cores).
    pub num_threads: usize,
    /// Fill-reducing ordering of the sparse Cholesky. AMD: the solver's `Automatic` also
    /// runs a nested-dissection analysis on systems this large and keeps the sparser one,
    /// on every update.
    pub ordering: solvers::FillReducingOrdering,
    /// Linear solver of the LM steps. Sparse Schur (an independent set of keyframes
    /// eliminated, block-sparse Cholesky of the rest) is about 2× faster than the sparse
    /// normal Cholesky on 1000 keyframes (`measure_update_time_1000_keyframes`).
    pub linear_solver: solvers::LinearSolverKind,
}

impl Default for PoseGraphOptions {
    fn default() -> Self {
        Self {
            sequential_edges: 5,
            loop_huber: 0.1,
            loop_yaw_weight: 0.1,
            sequential_yaw_weight: 1.0,
            max_iterations: 5,
            num_threads: 1,
            ordering: solvers::FillReducingOrdering::Amd,
            linear_solver: solvers::LinearSolverKind::SparseSchur,
        }
    }
}

/// A yaw + translation correction of a VIO frame (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Drift {
    /// `δψ` (rad).
    pub yaw: f64,
    /// `δp` (m, world).
    pub translation: [f64; 3],
}

impl Drift {
    /// The rotation `R_z(δψ)`.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw)
    }

    /// The corrected pose `(R_z(δψ) p_wb + δp, R_z(δψ) q_wb)`.
    pub fn apply(
        &self,
        p_wb: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
    ) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let r = self.rotation();
        (r * p_wb + Vector3::from(self.translation), r * q_wb)
    }

    /// The correction taking a VIO pose to its corrected pose (their yaws and positions;
    /// roll and pitch are the same in both, see the module docs).
    pub fn from_poses(vio: &Se3, corrected: &Se3) -> Self {
        let (_, _, yaw_v) = rpy_from_quaternion(&vio.rotation);
        let (_, _, yaw_o) = rpy_from_quaternion(&corrected.rotation);
        Self::between(&vio.translation, yaw_v, &corrected.translation, yaw_o)
    }

    /// The correction taking VIO `(p_v, ψ_v)` to optimised `(p_o, ψ_o)`.
    fn between(p_v: &Vector3<f64>, yaw_v: f64, p_o: &Vector3<f64>, yaw_o: f64) -> Self {
        let yaw = wrap_angle(yaw_o - yaw_v);
        let r = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        Self {
            yaw,
            translation: (p_o - r * p_v).into(),
        }
    }
}

/// A verified loop between keyframes `i` (older) and `j` (newer): `T_ij = T_wi⁻¹ T_wj`
/// (body frames).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopEdge {
    /// Older keyframe.
    pub i: usize,
    /// Newer keyframe.
    pub j: usize,
    /// `T_ij`.
    pub t_ij: Se3,
}

#[derive(Debug, Clone, PartialEq)]
struct Keyframe {
    segment: usize,
    p_vio: Vector3<f64>,
    q_vio: UnitQuaternion<f64>,
    roll: f64,
    pitch: f64,
    yaw_vio: f64,
    /// `[x, y, z, ψ]`.
    state: [f64; 4],
    /// Held constant (a keyframe of a loaded map).
    fixed: bool,
}

/// The 4-DOF global pose graph (see the module docs); synchronous, see [`PoseGraphWorker`]
/// for the threaded use.
#[derive(Debug, Clone, Default)]
pub struct GlobalPoseGraph {
    options: PoseGraphOptions,
    keyframes: Vec<Keyframe>,
    loops: Vec<(LoopEdge, [f64; 3], f64)>,
    /// Union-find over segments: parent of each segment id.
    group: std::collections::BTreeMap<usize, usize>,
    /// Drift of each segment.
    drift: std::collections::BTreeMap<usize, Drift>,
}

/// The outcome of an optimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseGraphUpdate {
    /// Corrected `(p_wb, q_wb [x, y, z, w])` of every keyframe, in order of addition.
    pub poses: Vec<([f64; 3], [f64; 4])>,
    /// Drift of the newest keyframe's segment (apply it to the live VIO output).
    pub drift: Drift,
    /// Keyframes in the graph.
    pub num_keyframes: usize,
    /// Loop edges in the graph.
    pub num_loops: usize,
    /// Wall time of the update (build + solve) (s).
    pub solve_time_s: f64,
    /// Solver iterations.
    pub iterations: usize,
    /// Of `solve_time_s`: the solver's preprocessing (program, symbolic analysis) (s).
    pub preprocess_s: f64,
    /// Of `solve_time_s`: residual and Jacobian evaluation (s).
    pub evaluation_s: f64,
    /// Of `solve_time_s`: linear solves (s).
    pub linear_solver_s: f64,
    /// Error of the last solve, if any (the previous states are kept).
    pub error: Option<String>,
    /// The last [`PoseGraphWorker::request_update`] ticket answered (0: none).
    pub ticket: u64,
}

impl GlobalPoseGraph {
    /// An empty graph.
    pub fn new(options: PoseGraphOptions) -> Self {
        Self {
            options,
            ..Default::default()
        }
    }

    fn root(&self, segment: usize) -> usize {
        let mut s = segment;
        while let Some(&p) = self.group.get(&s) {
            if p == s {
                break;
            }
            s = p;
        }
        s
    }

    /// Number of keyframes.
    pub fn len(&self) -> usize {
        self.keyframes.len()
    }

    /// Whether the graph has no keyframe.
    pub fn is_empty(&self) -> bool {
        self.keyframes.is_empty()
    }

    /// Number of loop edges.
    pub fn num_loops(&self) -> usize {
        self.loops.len()
    }

    /// Adds a keyframe with its VIO pose; returns its index. It is placed with its segment's
    /// current drift.
    pub fn add_keyframe(
        &mut self,
        segment: usize,
        p_wb: Vector3<f64>,
        q_wb: UnitQuaternion<f64>,
    ) -> Result<usize, LoopClosureError> {
        self.push_keyframe(segment, p_wb, q_wb, false)
    }

    /// Adds a keyframe held constant at `T_wb` (a keyframe of a loaded map, whose frame is
    /// the reference): no drift, never moved by the optimisation.
    pub fn add_fixed_keyframe(
        &mut self,
        segment: usize,
        p_wb: Vector3<f64>,
        q_wb: UnitQuaternion<f64>,
    ) -> Result<usize, LoopClosureError> {
        self.push_keyframe(segment, p_wb, q_wb, true)
    }

    fn push_keyframe(
        &mut self,
        segment: usize,
        p_wb: Vector3<f64>,
        q_wb: UnitQuaternion<f64>,
        fixed: bool,
    ) -> Result<usize, LoopClosureError> {
        if !p_wb.iter().all(|v| v.is_finite()) || !q_wb.coords.iter().all(|v| v.is_finite()) {
            return Err(LoopClosureError::InvalidInput(
                "keyframe pose is not finite".into(),
            ));
        }
        self.group.entry(segment).or_insert(segment);
        let drift = *self.drift.entry(segment).or_default();
        let (roll, pitch, yaw_vio) = rpy_from_quaternion(&q_wb);
        let (p, q) = drift.apply(&p_wb, &q_wb);
        let (_, _, yaw) = rpy_from_quaternion(&q);
        self.keyframes.push(Keyframe {
            segment,
            p_vio: p_wb,
            q_vio: q_wb,
            roll,
            pitch,
            yaw_vio,
            state: [p.x, p.y, p.z, yaw],
            fixed,
        });
        Ok(self.keyframes.len() - 1)
    }

    /// Adds a loop edge (see the module docs); merges the two keyframes' groups of segments
    /// when they differ.
    pub fn add_loop(&mut self, edge: LoopEdge) -> Result<(), LoopClosureError> {
        let n = self.keyframes.len();
        if edge.i >= n || edge.j >= n || edge.i == edge.j || !edge.t_ij.is_finite() {
            return Err(LoopClosureError::InvalidInput(format!(
                "loop {} -> {} with {} keyframes (indices must exist, differ, pose finite)",
                edge.i, edge.j, n
            )));
        }
        let ki = &self.keyframes[edge.i];
        let p_ij: [f64; 3] = edge.t_ij.translation.into();
        let (_, _, yaw_i) = rpy_from_quaternion(&ki.q_vio);
        let (_, _, yaw_ij_abs) = rpy_from_quaternion(&(ki.q_vio * edge.t_ij.rotation));
        let yaw_ij = wrap_angle(yaw_ij_abs - yaw_i);
        let (gi, gj) = (
            self.root(ki.segment),
            self.root(self.keyframes[edge.j].segment),
        );
        if gi != gj {
            // Move group gj rigidly so that keyframe j sits where the loop puts it.
            let si = self.keyframes[edge.i].state;
            let kj = &self.keyframes[edge.j];
            let r_i = rotation_from_rpy(ki.roll, ki.pitch, si[3]);
            let p_target = Vector3::new(si[0], si[1], si[2]) + r_i * Vector3::from(p_ij);
            let yaw_target = si[3] + yaw_ij;
            let shift = Drift::between(
                &Vector3::new(kj.state[0], kj.state[1], kj.state[2]),
                kj.state[3],
                &p_target,
                yaw_target,
            );
            let r = shift.rotation();
            let t = Vector3::from(shift.translation);
            for k in 0..n {
                if self.root(self.keyframes[k].segment) == gj {
                    let s = &mut self.keyframes[k].state;
                    let p = r * Vector3::new(s[0], s[1], s[2]) + t;
                    *s = [p.x, p.y, p.z, s[3] + shift.yaw];
                }
            }
            let segments: Vec<usize> = self.group.keys().copied().collect();
            for s in segments {
                if self.root(s) == gj {
                    let d = self.drift.entry(s).or_default();
                    let p = r * Vector3::from(d.translation) + t;
                    *d = Drift {
                        yaw: wrap_angle(d.yaw + shift.yaw),
                        translation: p.into(),
                    };
                }
            }
            self.group.insert(gj, gi);
        }
        self.loops.push((edge, p_ij, yaw_ij));
        Ok(())
    }

    /// Optimises all keyframes (see the module docs), updates the drifts.
    pub fn optimize(&mut self) -> PoseGraphUpdate {
        let start = Instant::now();
        let (times, error) = match self.solve() {
            Ok(t) => (t, None),
            Err(e) => (SolveTimes::default(), Some(e.to_string())),
        };
        self.update_drifts();
        let mut u = self.update(start.elapsed().as_secs_f64(), times.iterations, error);
        u.preprocess_s = times.preprocess_s;
        u.evaluation_s = times.evaluation_s;
        u.linear_solver_s = times.linear_solver_s;
        u
    }

    fn solve(&mut self) -> Result<SolveTimes, LoopClosureError> {
        let n = self.keyframes.len();
        if n < 2 {
            return Ok(SolveTimes::default());
        }
        let o = self.options;
        let err = |e: &dyn std::fmt::Display| LoopClosureError::Solve(e.to_string());
        let mut problem = Problem::new();
        problem.reserve(n, 4 * n, n * o.sequential_edges + self.loops.len());
        let ids: Vec<_> = self
            .keyframes
            .iter()
            .map(|k| problem.add_parameter_block(&k.state))
            .collect();
        // Gauge: the first keyframe of every group; and the keyframes of a loaded map.
        let mut fixed = std::collections::BTreeSet::new();
        for (k, kf) in self.keyframes.iter().enumerate() {
            if fixed.insert(self.root(kf.segment)) || kf.fixed {
                problem.set_constant(ids[k]).map_err(|e| err(&e))?;
            }
        }
        let wseq = [1.0, 1.0, 1.0, o.sequential_yaw_weight];
        for j in 0..n {
            let kj = &self.keyframes[j];
            let mut found = 0;
            for i in (0..j).rev() {
                if found >= o.sequential_edges {
                    break;
                }
                let ki = &self.keyframes[i];
                if ki.segment != kj.segment {
                    continue;
                }
                found += 1;
                if ki.fixed && kj.fixed {
                    continue;
                }
                let p_ij = ki.q_vio.inverse() * (kj.p_vio - ki.p_vio);
                let edge = FourDofEdge::odometry(
                    p_ij.into(),
                    wrap_angle(kj.yaw_vio - ki.yaw_vio),
                    ki.roll,
                    ki.pitch,
                    wseq,
                )
                .map_err(|e| err(&e))?;
                problem
                    .add_residual_block(edge, None, &[ids[i], ids[j]])
                    .map_err(|e| err(&e))?;
            }
        }
        let wloop = [1.0, 1.0, 1.0, o.loop_yaw_weight];
        for (e, p_ij, yaw_ij) in &self.loops {
            let ki = &self.keyframes[e.i];
            if ki.fixed && self.keyframes[e.j].fixed {
                continue;
            }
            let edge = FourDofEdge::loop_closure(*p_ij, *yaw_ij, ki.roll, ki.pitch, wloop)
                .map_err(|e| err(&e))?;
            let loss = edge.loss(o.loop_huber);
            problem
                .add_residual_block(edge, loss, &[ids[e.i], ids[e.j]])
                .map_err(|e| err(&e))?;
        }
        let options = solvers::Options {
            max_iterations: o.max_iterations.max(1),
            num_threads: o.num_threads,
            fill_reducing_ordering: o.ordering,
            linear_solver: o.linear_solver,
            ..Default::default()
        };
        let summary = solvers::solve(&mut problem, &options).map_err(|e| err(&e))?;
        for (k, id) in ids.iter().enumerate() {
            let v = problem.parameter_values(*id).map_err(|e| err(&e))?;
            if v.iter().all(|x| x.is_finite()) {
                self.keyframes[k].state = [v[0], v[1], v[2], wrap_angle(v[3])];
            }
        }
        let t = &summary.times;
        Ok(SolveTimes {
            iterations: summary.iterations.len(),
            preprocess_s: t.preprocessor_s,
            evaluation_s: t.residual_evaluation_s + t.jacobian_evaluation_s,
            linear_solver_s: t.linear_solver_s,
        })
    }

    fn update_drifts(&mut self) {
        for kf in &self.keyframes {
            let s = &kf.state;
            let d = Drift::between(&kf.p_vio, kf.yaw_vio, &Vector3::new(s[0], s[1], s[2]), s[3]);
            self.drift.insert(kf.segment, d);
        }
    }

    /// The drift of a segment (zero for an unknown segment).
    pub fn drift(&self, segment: usize) -> Drift {
        self.drift.get(&segment).copied().unwrap_or_default()
    }

    /// The corrected pose `T_wb` of keyframe `k`: optimised yaw and position, VIO roll and
    /// pitch.
    pub fn pose(&self, k: usize) -> Option<Se3> {
        let kf = self.keyframes.get(k)?;
        let s = &kf.state;
        let r: Matrix3<f64> = rotation_from_rpy(kf.roll, kf.pitch, s[3]);
        Some(Se3::from_matrix_parts(r, Vector3::new(s[0], s[1], s[2])))
    }

    fn update(
        &self,
        solve_time_s: f64,
        iterations: usize,
        error: Option<String>,
    ) -> PoseGraphUpdate {
        let poses = (0..self.keyframes.len())
            .filter_map(|k| self.pose(k))
            .map(|p| {
                let q = p.rotation.coords;
                (p.translation.into(), [q.x, q.y, q.z, q.w])
            })
            .collect();
        PoseGraphUpdate {
            poses,
            drift: self
                .keyframes
                .last()
                .map_or_else(Drift::default, |k| self.drift(k.segment)),
            num_keyframes: self.keyframes.len(),
            num_loops: self.loops.len(),
            solve_time_s,
            iterations,
            preprocess_s: 0.0,
            evaluation_s: 0.0,
            linear_solver_s: 0.0,
            error,
            ticket: 0,
        }
    }
}

/// Iterations and times of one solve.
#[derive(Debug, Clone, Copy, Default)]
struct SolveTimes {
    iterations: usize,
    preprocess_s: f64,
    evaluation_s: f64,
    linear_solver_s: f64,
}

enum Command {
    /// Segment, `p_wb`, `q_wb`, fixed.
    Keyframe(usize, Vector3<f64>, UnitQuaternion<f64>, bool),
    Loop(LoopEdge),
    Optimize(u64),
}

/// [`GlobalPoseGraph`] on its own thread: commands are sent without waiting; the worker
/// optimises after every batch of commands that brought a loop (or an explicit
/// [`Self::request_update`]) and sends back a [`PoseGraphUpdate`], read with [`Self::poll`].
#[derive(Debug)]
pub struct PoseGraphWorker {
    commands: Option<Sender<Command>>,
    updates: Receiver<PoseGraphUpdate>,
    handle: Option<JoinHandle<()>>,
    latest: Option<PoseGraphUpdate>,
    tickets: u64,
}

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Command::Keyframe(..) => "Keyframe",
            Command::Loop(_) => "Loop",
            Command::Optimize(_) => "Optimize",
        })
    }
}

impl PoseGraphWorker {
    /// Starts the worker thread.
    pub fn spawn(options: PoseGraphOptions) -> Self {
        let (tx, rx) = mpsc::channel::<Command>();
        let (utx, urx) = mpsc::channel();
        let handle = std::thread::spawn(move || {
            let mut graph = GlobalPoseGraph::new(options);
            let mut last_ticket = 0;
            while let Ok(first) = rx.recv() {
                let mut dirty = false;
                let mut ticket = None;
                let mut pending = Some(first);
                while let Some(cmd) = pending.take().or_else(|| rx.try_recv().ok()) {
                    match cmd {
                        Command::Keyframe(s, p, q, fixed) => {
                            // Non-finite poses were rejected by the sender.
                            let _ = graph.push_keyframe(s, p, q, fixed);
                        }
                        Command::Loop(e) => dirty |= graph.add_loop(e).is_ok(),
                        Command::Optimize(t) => {
                            dirty = true;
                            ticket = Some(t);
                        }
                    }
                }
                if dirty {
                    let mut update = graph.optimize();
                    if let Some(t) = ticket {
                        last_ticket = t;
                    }
                    update.ticket = last_ticket;
                    if utx.send(update).is_err() {
                        break;
                    }
                }
            }
        });
        Self {
            commands: Some(tx),
            updates: urx,
            handle: Some(handle),
            latest: None,
            tickets: 0,
        }
    }

    fn send(&self, c: Command) -> Result<(), LoopClosureError> {
        self.commands
            .as_ref()
            .and_then(|tx| tx.send(c).ok())
            .ok_or_else(|| LoopClosureError::Solve("the pose-graph worker has stopped".into()))
    }

    /// Queues a keyframe (indices follow the order of the calls).
    pub fn add_keyframe(
        &self,
        segment: usize,
        p_wb: Vector3<f64>,
        q_wb: UnitQuaternion<f64>,
    ) -> Result<(), LoopClosureError> {
        self.queue_keyframe(segment, p_wb, q_wb, false)
    }

    /// Queues a keyframe held constant (see [`GlobalPoseGraph::add_fixed_keyframe`]).
    pub fn add_fixed_keyframe(
        &self,
        segment: usize,
        p_wb: Vector3<f64>,
        q_wb: UnitQuaternion<f64>,
    ) -> Result<(), LoopClosureError> {
        self.queue_keyframe(segment, p_wb, q_wb, true)
    }

    /// Checks a keyframe pose is finite and queues it, `fixed` or free.
    fn queue_keyframe(
        &self,
        segment: usize,
        p_wb: Vector3<f64>,
        q_wb: UnitQuaternion<f64>,
        fixed: bool,
    ) -> Result<(), LoopClosureError> {
        if !p_wb.iter().all(|v| v.is_finite()) || !q_wb.coords.iter().all(|v| v.is_finite()) {
            return Err(LoopClosureError::InvalidInput(
                "keyframe pose is not finite".into(),
            ));
        }
        self.send(Command::Keyframe(segment, p_wb, q_wb, fixed))
    }

    /// Queues a loop edge (an optimisation follows).
    pub fn add_loop(&self, edge: LoopEdge) -> Result<(), LoopClosureError> {
        self.send(Command::Loop(edge))
    }

    /// Asks for an optimisation and update even without a new loop; returns the ticket the
    /// answering update carries.
    pub fn request_update(&mut self) -> Result<u64, LoopClosureError> {
        self.tickets += 1;
        self.send(Command::Optimize(self.tickets))?;
        Ok(self.tickets)
    }

    /// The newest update received so far (non-blocking).
    pub fn poll(&mut self) -> Option<&PoseGraphUpdate> {
        while let Ok(u) = self.updates.try_recv() {
            self.latest = Some(u);
        }
        self.latest.as_ref()
    }

    /// Requests an update and blocks until it arrives (for tests and the end of a run).
    pub fn flush(&mut self) -> Result<PoseGraphUpdate, LoopClosureError> {
        let ticket = self.request_update()?;
        loop {
            let u = self
                .updates
                .recv()
                .map_err(|_| LoopClosureError::Solve("the pose-graph worker has stopped".into()))?;
            let done = u.ticket >= ticket;
            self.latest = Some(u);
            if done {
                return self
                    .latest
                    .clone()
                    .ok_or_else(|| LoopClosureError::Solve("no update".into()));
            }
        }
    }
}

impl Drop for PoseGraphWorker {
    fn drop(&mut self) {
        self.commands.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// `n` keyframes on a circle (radius 3 m) with a little roll/pitch, `laps` times around.
    fn truth(n: usize, laps: f64) -> Vec<Se3> {
        (0..n)
            .map(|k| {
                let a = laps * std::f64::consts::TAU * k as f64 / n as f64;
                let p = Vector3::new(3.0 * a.cos(), 3.0 * a.sin(), 0.2 * (3.0 * a).sin());
                let q = UnitQuaternion::from_euler_angles(0.05 * a.sin(), 0.03 * a.cos(), a + 1.5);
                Se3::new(q, p)
            })
            .collect()
    }

    /// Odometry: the true increments with yaw and position noise (random-walk drift).
    fn drifted(truth: &[Se3], seed: u64, yaw_sigma: f64, p_sigma: f64) -> Vec<Se3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = vec![truth[0]];
        for k in 1..truth.len() {
            let d = truth[k - 1].inverse().compose(&truth[k]);
            let prev = out[k - 1];
            let dyaw = yaw_sigma * (rng.random::<f64>() - 0.5) * 3.46;
            let dp = Vector3::new(rng.random(), rng.random(), rng.random())
                .map(|v: f64| (v - 0.5) * 3.46 * p_sigma);
            // Yaw noise about the world z axis keeps roll and pitch those of the truth.
            let q = UnitQuaternion::from_euler_angles(0.0, 0.0, dyaw) * prev.rotation * d.rotation;
            let pos = prev.translation + prev.rotation * d.translation + dp;
            out.push(Se3::new(q, pos));
        }
        out
    }

    /// The loop edge `i → j` with the true relative pose `T_ij = T_i⁻¹ T_j`.
    fn true_loop(truth: &[Se3], i: usize, j: usize) -> LoopEdge {
        LoopEdge {
            i,
            j,
            t_ij: truth[i].inverse().compose(&truth[j]),
        }
    }

    fn rmse(graph: &GlobalPoseGraph, truth: &[Se3]) -> f64 {
        let s: f64 = truth
            .iter()
            .enumerate()
            .map(|(k, t)| (graph.pose(k).unwrap().translation - t.translation).norm_squared())
            .sum();
        (s / truth.len() as f64).sqrt()
    }

    #[test]
    fn loops_remove_drift_and_drift_maps_vio_to_corrected() {
        let gt = truth(80, 2.0);
        let odo = drifted(&gt, 3, 0.02, 0.02);
        let mut g = GlobalPoseGraph::new(PoseGraphOptions {
            max_iterations: 20,
            ..Default::default()
        });
        for p in &odo {
            g.add_keyframe(0, p.translation, p.rotation).unwrap();
        }
        let before = g.optimize();
        assert!(before.error.is_none());
        let e0 = rmse(&g, &gt);
        // Second lap revisits the first: loops k ↔ k + 40 with the true relative pose.
        for k in 0..40 {
            g.add_loop(true_loop(&gt, k, k + 40)).unwrap();
        }
        let u = g.optimize();
        let e1 = rmse(&g, &gt);
        println!(
            "MEASURE pose graph RMSE without loops {e0:.3} m, with {e1:.3} m, {:.2} ms",
            u.solve_time_s * 1e3
        );
        assert!(u.error.is_none(), "{:?}", u.error);
        assert!(e1 < 0.5 * e0, "{e0} {e1}");
        assert_eq!(u.num_loops, 40);
        // The drift maps the last VIO pose onto its optimised pose.
        let last = odo.len() - 1;
        let (p, q) = u.drift.apply(&odo[last].translation, &odo[last].rotation);
        let opt = g.pose(last).unwrap();
        assert!((p - opt.translation).norm() < 1e-9);
        assert!(q.angle_to(&opt.rotation) < 1e-9);
        // Roll and pitch stay those of VIO.
        let (r0, p0, _) = rpy_from_quaternion(&odo[10].rotation);
        let (r1, p1, _) = rpy_from_quaternion(&g.pose(10).unwrap().rotation);
        assert!((r0 - r1).abs() < 1e-9 && (p0 - p1).abs() < 1e-9);
        // Bad input.
        assert!(g
            .add_loop(LoopEdge {
                i: 0,
                j: 999,
                t_ij: Se3::identity()
            })
            .is_err());
        assert!(g
            .add_keyframe(
                0,
                Vector3::new(f64::NAN, 0.0, 0.0),
                UnitQuaternion::identity()
            )
            .is_err());
    }

    #[test]
    fn a_loop_merges_two_segments() {
        let gt = truth(60, 1.5);
        let mut g = GlobalPoseGraph::new(PoseGraphOptions::default());
        // Segment 0: the first 40 keyframes in the true frame; segment 1 (after a reset): the
        // rest in a VIO frame turned by 1 rad and shifted.
        let reset = Se3::new(
            UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
            Vector3::new(5.0, -2.0, 0.3),
        );
        for (k, t) in gt.iter().enumerate() {
            let (seg, p) = if k < 40 {
                (0, *t)
            } else {
                (1, reset.compose(t))
            };
            g.add_keyframe(seg, p.translation, p.rotation).unwrap();
        }
        // Keyframes 50..60 revisit 0..10 (1.5 laps of 60: k + 40 is k's place).
        for k in 0..10 {
            g.add_loop(true_loop(&gt, k, k + 40)).unwrap();
        }
        let u = g.optimize();
        assert!(u.error.is_none());
        let e = rmse(&g, &gt);
        assert!(e < 1e-6, "{e}");
        // The live drift of segment 1 undoes the reset.
        let d = g.drift(1);
        let (p, _) = d.apply(
            &reset.compose(&gt[59]).translation,
            &UnitQuaternion::identity(),
        );
        assert!((p - gt[59].translation).norm() < 1e-6);
    }

    #[test]
    fn worker_answers_without_blocking_the_caller() {
        let gt = truth(40, 1.0);
        let mut w = PoseGraphWorker::spawn(PoseGraphOptions::default());
        for t in &gt {
            w.add_keyframe(0, t.translation, t.rotation).unwrap();
        }
        w.add_loop(true_loop(&gt, 0, 39)).unwrap();
        let u = w.flush().unwrap();
        assert_eq!(u.num_keyframes, 40);
        assert_eq!(u.num_loops, 1);
        assert!(u.error.is_none());
        for (k, t) in gt.iter().enumerate() {
            assert!((Vector3::from(u.poses[k].0) - t.translation).norm() < 1e-6);
        }
        assert!(w.poll().is_some());
        assert!(w
            .add_keyframe(
                0,
                Vector3::new(f64::INFINITY, 0.0, 0.0),
                UnitQuaternion::identity()
            )
            .is_err());
    }

    /// The update time for 1000 keyframes (5 sequential edges each, 100 loops), with the
    /// solver settings before (automatic ordering, sparse normal Cholesky) and now: run with
    /// `cargo test --release -p vins --lib loop_closure::pose_graph -- --ignored --nocapture`.
    #[test]
    #[ignore = "measurement"]
    fn measure_update_time_1000_keyframes() {
        let gt = truth(1000, 4.0);
        let odo = drifted(&gt, 5, 0.01, 0.01);
        use solvers::{FillReducingOrdering as F, LinearSolverKind as L};
        for (ordering, linear_solver) in [
            (F::Automatic, L::SparseNormalCholesky),
            (F::Amd, L::SparseNormalCholesky),
            (F::Amd, L::SparseSchur),
        ] {
            let mut g = GlobalPoseGraph::new(PoseGraphOptions {
                ordering,
                linear_solver,
                ..Default::default()
            });
            for p in &odo {
                g.add_keyframe(0, p.translation, p.rotation).unwrap();
            }
            for k in (0..750).step_by(15) {
                for lap in 1..=3 {
                    let j = k + 250 * lap;
                    if j < 1000 {
                        g.add_loop(LoopEdge {
                            i: k,
                            j,
                            t_ij: gt[k].inverse().compose(&gt[j]),
                        })
                        .unwrap();
                    }
                }
            }
            let mut times = Vec::new();
            for _ in 0..5 {
                let u = g.optimize();
                assert!(u.error.is_none());
                times.push(u.solve_time_s * 1e3);
                println!(
                "  {ordering:?} {linear_solver:?}: {:.1} ms = preprocess {:.1} + evaluation {:.1} + linear {:.1} + rest, {} iterations",
                u.solve_time_s * 1e3,
                u.preprocess_s * 1e3,
                u.evaluation_s * 1e3,
                u.linear_solver_s * 1e3,
                u.iterations
            );
            }
            println!(
            "MEASURE pose-graph update ({ordering:?}, {linear_solver:?}), 1000 keyframes, {} loops: {:.1?} ms (median {:.1} ms), RMSE {:.3} m",
            g.num_loops(),
            times,
            {
                let mut t = times.clone();
                t.sort_by(f64::total_cmp);
                t[2]
            },
            rmse(&g, &gt)
        );
        }
    }
}
