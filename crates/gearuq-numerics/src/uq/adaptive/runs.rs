//! Running a box's nodes: through the batch kernel, eight nodes to a lane group, whose observer hands every
//! lane's state at every point straight to the box's sums (no node's path is stored); or one node after
//! another with the reference step loop, for the systems the kernel has no fixed size for (and to pin the
//! batch path to the old one).
//!
//! The kernel reports a point's groups in group order, so each entry of the box's sums still receives its
//! nodes in node order: the sums are those of the node-by-node loop over the same paths. The paths
//! themselves are the kernel's (the split form for the gear, which rounds differently from the reference
//! step loop's dense form), the same bits under every instruction set; a box's batch depends on the box
//! alone, so neither does the thread count change them.

use super::evaluate::{node_failure, Acc, Node};
use super::reduce::{gather_rows, GroupWeights};
use super::Context;
use crate::dynamics::batch::{trace_batch, Observed, Stepper, LANES};
use crate::uq::qoi::{evaluate, Mesh, Tracker, Tracking};
use crate::uq::sampling::{model_at, record, Failure, Model};

/// How the solver integrates its nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integration {
    /// Through the batch kernel wherever it has the system's size (the default).
    Batch,
    /// Each node on its own with the reference step loop (the path before the batch kernel: benchmarks and
    /// tests compare the two).
    PerNode,
}

impl Context<'_> {
    /// Runs `nodes` (consecutive nodes of one box) and adds each one's deviations into `acc`, in node order;
    /// a node that cannot be built or integrated is recorded as a failure instead.
    pub(super) fn run_nodes(&self, nodes: &[Node], acc: &mut Acc) {
        let models: Vec<Result<Model, String>> =
            nodes.iter().map(|n| model_at(self.problem, &n.values).map_err(|e| e.to_string())).collect();
        let backlash = models.iter().any(|m| matches!(m, Ok(Model::Backlash(_))));
        // The batch kernel runs a backlash mesh in the split form only, which the gear (8 DOF) has.
        match (self.integration, self.problem.system.dof(), backlash) {
            (Integration::Batch, 8, _) => self.run_batch::<8>(nodes, models, acc),
            (Integration::Batch, 1, false) => self.run_batch::<1>(nodes, models, acc),
            (Integration::Batch, 2, false) => self.run_batch::<2>(nodes, models, acc),
            _ => {
                acc.written();
                let mut path = Vec::new();
                for (node, model) in nodes.iter().zip(models) {
                    if let Err(reason) = model.and_then(|m| self.run_alone(&m, node, acc, &mut path)) {
                        acc.failures.push(Failure { index: node.index as u64, values: node.values.clone(), reason });
                    }
                }
            }
        }
    }

    /// The mesh a node's derived outputs and QoIs need (none when nothing beyond the coordinates is asked).
    fn node_mesh(&self, node: &Node, model: &Model) -> Option<Mesh> {
        if self.request.outputs.is_empty() && self.qois.is_empty() {
            return None;
        }
        self.problem.system.mesh(&node.values, model.linear())
    }

    /// `nodes` through the batch kernel for N-DOF systems, the tracked QoIs by a [`Tracker`] in lane form.
    fn run_batch<const N: usize>(&self, nodes: &[Node], models: Vec<Result<Model, String>>, acc: &mut Acc) {
        let schedule = self.problem.schedule;
        let (mut steppers, mut kept, mut meshes) = (Vec::new(), Vec::new(), Vec::new());
        for (k, (node, model)) in nodes.iter().zip(models).enumerate() {
            let built = model.and_then(|m| {
                let stepper = match &m {
                    Model::Linear(s) => Stepper::<N>::new(s, schedule),
                    Model::Backlash(b) => Stepper::<N>::with_backlash(b, schedule),
                };
                Ok((stepper.map_err(node_failure)?, m))
            });
            match built {
                Ok((stepper, model)) => {
                    meshes.push(self.node_mesh(node, &model));
                    steppers.push(stepper);
                    kept.push(k);
                }
                Err(reason) => {
                    acc.failures.push(Failure { index: node.index as u64, values: node.values.clone(), reason })
                }
            }
        }
        if steppers.is_empty() {
            return;
        }
        let lanes: Vec<usize> = (0..steppers.len()).collect();
        let tracking = Tracking { outputs: &[], reference: &[], qois: &self.qois };
        // The solver reduces the observed states itself, so the batch runs without the kernel's power sums, and
        // takes each node's QoI values from the tracker, not its weighted moments: zero weights there.
        let weights = vec![0.0; steppers.len()];
        let mut tracker = (!self.qois.is_empty()).then(|| Tracker::new(tracking, schedule, meshes.clone(), &weights));
        let derived = !self.request.outputs.is_empty();
        let columns = self.columns;
        let groups: Vec<GroupWeights> = kept
            .chunks(LANES)
            .map(|lanes| GroupWeights::new(&lanes.iter().map(|&k| &nodes[k]).collect::<Vec<_>>()))
            .collect();
        let mut rows = std::mem::take(&mut acc.rows);
        // The box's first lane group is the first to reach every entry (a point's groups come in group order):
        // it writes the sums an earlier box left instead of adding into them.
        // A streamed box's sums hold one tile: its first group writes them at every tile, and its last finishes
        // the tile's part of the leaf.
        let fresh = acc.unwritten;
        let streamed = acc.streamed.is_some();
        let tiles = self.adds_tiles();
        let mut observe = |seen: Observed<'_, N>| {
            let overwrite = (fresh || streamed) && seen.first == 0;
            let weights = &groups[seen.first / LANES];
            if tiles {
                // The gear's coordinates, one germ: the whole tile in one call.
                acc.add_tile(self, &seen, weights, overwrite);
                if streamed && seen.first / LANES + 1 == groups.len() {
                    acc.finish_tile(seen.points());
                }
            } else if columns > 0 {
                // Point by point (with no assessed column, QoIs only, there is nothing to add).
                for (point, lanes) in seen.iter() {
                    if derived {
                        let level = schedule.level(point);
                        for (l, row) in rows.chunks_exact_mut(columns).take(seen.used).enumerate() {
                            let q: [f64; N] = std::array::from_fn(|i| lanes[i][l]);
                            self.fill_row(&q, meshes[seen.first + l].as_ref(), level, row);
                        }
                    } else {
                        // Coordinates only: straight from the lanes.
                        gather_rows(lanes, self.problem.outputs, seen.used, &mut rows);
                    }
                    acc.add_rows(self, point, weights, &mut rows, overwrite);
                }
            }
            if let Some(t) = tracker.as_mut() {
                t.observe_lanes(seen, &lanes);
            }
        };
        let observer = (0..=schedule.steps, &mut observe as &mut dyn FnMut(Observed<'_, N>));
        let outcomes = trace_batch(&steppers, &self.plan, observer);
        acc.rows = rows;
        // Every entry written by the first group (or the box broken by a failed lane, its sums never read).
        acc.unwritten = false;
        for (b, outcome) in outcomes.into_iter().enumerate() {
            let node = &nodes[kept[b]];
            match outcome {
                Ok(()) => {
                    if let Some(t) = &tracker {
                        acc.qoi.push((node.index, t.qoi_values(b).collect()));
                    }
                }
                Err(e) => acc.failures.push(Failure {
                    index: node.index as u64,
                    values: node.values.clone(),
                    reason: node_failure(e),
                }),
            }
        }
    }

    /// One node on its own: the whole path recorded by the reference step loop (`path`: scratch, `points *
    /// dof`), its assessed columns added point by point, its QoIs evaluated on the path.
    fn run_alone(&self, model: &Model, node: &Node, acc: &mut Acc, path: &mut Vec<f64>) -> Result<(), String> {
        let schedule = self.problem.schedule;
        let n = self.problem.system.dof();
        let all: Vec<usize> = (0..n).collect();
        path.resize(schedule.points() * n, 0.0);
        record(model, schedule, &self.plan, &all, path).map_err(node_failure)?;
        let mesh = self.node_mesh(node, model);
        let qois = self
            .qois
            .iter()
            .map(|qoi| evaluate(qoi, mesh.as_ref(), schedule, path).map_err(|e| e.to_string()))
            .collect::<Result<Vec<f64>, String>>()?;
        for j in 0..schedule.points() {
            self.fill_row(&path[j * n..(j + 1) * n], mesh.as_ref(), schedule.level(j), &mut acc.row);
            acc.add_point(self, j, node);
        }
        if !self.qois.is_empty() {
            acc.qoi.push((node.index, qois));
        }
        Ok(())
    }
}
