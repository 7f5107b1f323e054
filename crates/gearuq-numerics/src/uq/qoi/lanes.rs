//! The QoIs of one batch group in lane form: the group's meshes side by side and each QoI's running statistics
//! for its eight lanes, updated by loops over the lanes (which the compiler vectorises) once per observed point,
//! instead of one [`Accumulator`](super::Accumulator) per run. Every lane sees exactly the operations, in the
//! order, that [`Accumulator::observe`](super::Accumulator::observe) applies to its run, so the values agree
//! bit for bit (`track::tests`).

use multiversion::multiversion;

use super::{Mesh, Output, Qoi, Quantity, Statistic};
use crate::dynamics::batch::{Observed, LANES};
use crate::dynamics::Schedule;

/// One value per lane.
type Lanes = [f64; LANES];

/// A group's meshes side by side: entry l of each array is lane l's (unused lanes hold zeros, and a static force of 1).
pub(super) struct LaneMesh {
    line: Vec<Lanes>,
    stiffness: Vec<Lanes>,
    static_deflection: Lanes,
    static_force: Lanes,
    /// The group's backlash, if its mesh is the backlash one (every run of a problem has the same mesh contact).
    backlash: Option<f64>,
}

impl LaneMesh {
    /// The meshes of a group's runs in lane form; None if a run has none, or their shapes differ from the
    /// system's `dof` or from one another.
    pub(super) fn new(meshes: &[Option<&Mesh>], dof: usize) -> Option<Self> {
        let meshes: Vec<&Mesh> = meshes.iter().copied().collect::<Option<_>>()?;
        let levels = meshes.first()?.stiffness.len();
        let backlash = meshes.first()?.backlash;
        if meshes.iter().any(|m| m.line.len() != dof || m.stiffness.len() != levels || m.backlash != backlash) {
            return None;
        }
        // Unused lanes get a static force of 1, so that their (unread) dynamic factor is no NaN.
        let lane = |f: &dyn Fn(&Mesh) -> f64, unused: f64| -> Lanes {
            std::array::from_fn(|l| meshes.get(l).map_or(unused, |m| f(m)))
        };
        Some(LaneMesh {
            line: (0..dof).map(|i| lane(&|m| m.line[i], 0.0)).collect(),
            stiffness: (0..levels).map(|v| lane(&|m| m.stiffness[v], 0.0)).collect(),
            static_deflection: lane(&|m| m.static_deflection, 0.0),
            static_force: lane(&|m| m.static_force, 1.0),
            backlash,
        })
    }

    /// `dte = L^T q` lane by lane, summed in [`Mesh::dte`]'s order with plain multiply-adds, and the deflection
    /// and force of [`Mesh::deflection`] and [`Mesh::force`] where `needs` asks for them. Always inlined, so
    /// that in [`observe_group`] it is compiled for the instruction set of each of its builds.
    #[inline(always)]
    fn derived<const N: usize>(&self, level: usize, q: &[Lanes; N], needs: Needs) -> Derived {
        let mesh = self;
        let mut dte = [0.0; LANES];
        for (row, x) in mesh.line.iter().zip(q) {
            for l in 0..LANES {
                dte[l] += row[l] * x[l];
            }
        }
        let mut deflection = [0.0; LANES];
        let mut force = [0.0; LANES];
        if needs.deflection {
            for l in 0..LANES {
                deflection[l] = dte[l] + mesh.static_deflection[l];
            }
        }
        if needs.force {
            let k = &mesh.stiffness[level];
            match mesh.backlash {
                None => {
                    for l in 0..LANES {
                        force[l] = k[l] * deflection[l];
                    }
                }
                Some(_) => {
                    for l in 0..LANES {
                        force[l] = super::force_of(k[l], deflection[l], mesh.backlash);
                    }
                }
            }
        }
        Derived { dte, deflection, force }
    }
}

/// One QoI's running statistics over the eight lanes of a group. Only the fields the QoI's value reads are
/// updated.
#[derive(Clone)]
struct LaneStats {
    sum_squares: Lanes,
    max: Lanes,
    min: Lanes,
    max_abs: Lanes,
    /// Steps with the mesh deflection negative (an integer count, exact in f64).
    lost: Lanes,
}

impl LaneStats {
    fn new() -> Self {
        LaneStats {
            sum_squares: [0.0; LANES],
            max: [f64::NEG_INFINITY; LANES],
            min: [f64::INFINITY; LANES],
            max_abs: [0.0; LANES],
            lost: [0.0; LANES],
        }
    }
}

/// The derived quantities of one point that the group's QoIs need, each formed only if one needs it.
#[derive(Clone, Copy)]
struct Derived {
    dte: Lanes,
    deflection: Lanes,
    force: Lanes,
}

impl Derived {
    /// The `separated` indicator of lane `lane`'s deflection.
    #[inline]
    fn separated(&self, lane: usize) -> f64 {
        super::definition::separated(self.deflection[lane])
    }
}

/// Every output's value at one point, lane by lane.
pub(super) struct SeriesPoint<'q, const N: usize> {
    derived: Derived,
    q: &'q [Lanes; N],
}

impl<const N: usize> SeriesPoint<'_, N> {
    /// `output`'s value in lane `lane`: [`Output::value`]'s bits.
    #[inline]
    pub(super) fn value(&self, output: Output, lane: usize) -> f64 {
        match output {
            Output::Coordinate(i) => self.q[i][lane],
            Output::Dte => self.derived.dte[lane],
            Output::MeshForce => self.derived.force[lane],
            Output::Separated => self.derived.separated(lane),
        }
    }
}

/// What the group's QoIs need of each point: which derived quantities to form.
#[derive(Clone, Copy)]
struct Needs {
    deflection: bool,
    force: bool,
}

/// The QoI state of one group: its meshes, and per QoI its statistics and the steps seen (the same for every
/// lane: all are observed at the same points).
pub(super) struct LaneGroup {
    mesh: LaneMesh,
    stats: Vec<LaneStats>,
    steps: Vec<usize>,
    needs: Needs,
    /// `alias[c]`: the first QoI equal to QoI c, whose statistics c reads (a job's `contact_loss` over the
    /// default window and the contact check are one QoI: it is accumulated once).
    alias: Vec<usize>,
    /// The points some QoI's window holds lie in `span` (empty without QoIs).
    span: std::ops::Range<usize>,
    /// The derived quantities of [`observe_group`]'s block of points (kept here: zeroing a fresh block per call
    /// cost as much as filling it).
    block: [Derived; BLOCK],
}

impl LaneGroup {
    /// A fresh group state for `qois` over `mesh`.
    pub(super) fn new(mesh: LaneMesh, qois: &[Qoi]) -> Self {
        let force = qois.iter().any(|q| {
            matches!(q.quantity, Quantity::DynamicFactor | Quantity::Statistic { output: Output::MeshForce, .. })
        });
        let deflection = force
            || qois.iter().any(|q| {
                matches!(q.quantity, Quantity::ContactLoss | Quantity::Statistic { output: Output::Separated, .. })
            });
        let alias = qois.iter().enumerate().map(|(c, q)| qois[..c].iter().position(|p| p == q).unwrap_or(c)).collect();
        let first = qois.iter().map(|q| q.window.first).min().unwrap_or(0);
        let end = qois.iter().map(|q| q.window.last + 1).max().unwrap_or(0);
        LaneGroup {
            mesh,
            stats: vec![LaneStats::new(); qois.len()],
            steps: vec![0; qois.len()],
            needs: Needs { deflection, force },
            alias,
            span: first..end,
            block: [Derived { dte: [0.0; LANES], deflection: [0.0; LANES], force: [0.0; LANES] }; BLOCK],
        }
    }

    /// Adds the reported points (dynamic component q, coordinate-major, at each) to every QoI whose window
    /// holds them ([`observe_group`]).
    #[inline]
    pub(super) fn observe<const N: usize>(&mut self, qois: &[Qoi], seen: &Observed<'_, N>, schedule: &Schedule) {
        observe_group(self, qois, seen, schedule);
    }

    /// The derived outputs at a point, every lane's, for the derived series' power sums.
    pub(super) fn series<'q, const N: usize>(&self, level: usize, q: &'q [Lanes; N]) -> SeriesPoint<'q, N> {
        SeriesPoint { derived: self.mesh.derived(level, q, Needs { deflection: true, force: true }), q }
    }

    /// QoI `c`'s value in lane `lane`, as [`Accumulator::value`](super::Accumulator::value) computes it.
    pub(super) fn value(&self, qois: &[Qoi], c: usize, lane: usize) -> f64 {
        let c = self.alias[c];
        let steps = self.steps[c];
        if steps == 0 {
            return 0.0;
        }
        let s = &self.stats[c];
        match qois[c].quantity {
            Quantity::Statistic { statistic, .. } => match statistic {
                Statistic::Rms => (s.sum_squares[lane] / steps as f64).sqrt(),
                Statistic::PeakToPeak => s.max[lane] - s.min[lane],
                Statistic::Max => s.max[lane],
                Statistic::Min => s.min[lane],
                Statistic::MaxAbs => s.max_abs[lane],
            },
            Quantity::DynamicFactor => s.max[lane],
            Quantity::ContactLoss => s.lost[lane] / steps as f64,
        }
    }
}

/// Adds one point's values `y` to the statistic's running fields (the [`Accumulator::add`](super::Accumulator::add)
/// updates the statistic's value reads).
#[inline(always)]
fn add(stats: &mut LaneStats, statistic: Statistic, y: &Lanes) {
    match statistic {
        Statistic::Rms => {
            for (s, y) in stats.sum_squares.iter_mut().zip(y) {
                *s += y * y;
            }
        }
        Statistic::PeakToPeak => {
            for ((max, min), y) in stats.max.iter_mut().zip(stats.min.iter_mut()).zip(y) {
                *max = max.max(*y);
                *min = min.min(*y);
            }
        }
        Statistic::Max => {
            for (max, y) in stats.max.iter_mut().zip(y) {
                *max = max.max(*y);
            }
        }
        Statistic::Min => {
            for (min, y) in stats.min.iter_mut().zip(y) {
                *min = min.min(*y);
            }
        }
        Statistic::MaxAbs => {
            for (max_abs, y) in stats.max_abs.iter_mut().zip(y) {
                *max_abs = max_abs.max(y.abs());
            }
        }
    }
}

/// Points whose derived quantities [`observe_group`] forms before it updates the QoIs: a time tile's (the
/// batch kernel reports at most 16 points a call), any longer run being taken in blocks.
const BLOCK: usize = 16;

/// [`LaneGroup::observe`]: the loops over the lanes, compiled for AVX-512 and AVX2 as well as the baseline (whose
/// SSE2 vectors hold two lanes of the eight). Plain multiplies, adds, compares and `max`/`min`, so every build
/// gives the same bits (`qoi::track_tests` pins them to the per-run definition).
///
/// Block by block: the derived quantities of the block's points first (`dte = L^T q` once per point, whatever
/// number of QoIs read it), then each QoI over its window's points of the block (its statistics can stay in
/// registers). Each lane of each QoI still takes its points in increasing order, so the order of its operations
/// is [`Accumulator::observe`](super::Accumulator::observe)'s.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn observe_group<const N: usize>(group: &mut LaneGroup, qois: &[Qoi], seen: &Observed<'_, N>, schedule: &Schedule) {
    let points = seen.points();
    let (from, to) = (points.start.max(group.span.start), points.end.min(group.span.end));
    let mut block = from;
    while block < to {
        let end = (block + BLOCK).min(to);
        for (d, point) in group.block.iter_mut().zip(block..end) {
            *d = group.mesh.derived(schedule.level(point), seen.lanes(point), group.needs);
        }
        for (c, qoi) in qois.iter().enumerate() {
            let (lo, hi) = (block.max(qoi.window.first), end.min(qoi.window.last + 1));
            if group.alias[c] != c || lo >= hi {
                continue;
            }
            group.steps[c] += hi - lo;
            let rows = &group.block[lo - block..hi - block];
            let stats = &mut group.stats[c];
            match qoi.quantity {
                Quantity::Statistic { output, statistic } => {
                    for (d, point) in rows.iter().zip(lo..hi) {
                        let indicator: Lanes;
                        let y: &Lanes = match output {
                            Output::Coordinate(i) => &seen.lanes(point)[i],
                            Output::Dte => &d.dte,
                            Output::MeshForce => &d.force,
                            Output::Separated => {
                                indicator = std::array::from_fn(|l| d.separated(l));
                                &indicator
                            }
                        };
                        add(stats, statistic, y);
                    }
                }
                Quantity::DynamicFactor => {
                    for d in rows {
                        let factor: Lanes = std::array::from_fn(|l| d.force[l] / group.mesh.static_force[l]);
                        add(stats, Statistic::Max, &factor);
                    }
                }
                Quantity::ContactLoss => {
                    for d in rows {
                        for l in 0..LANES {
                            stats.lost[l] += if d.deflection[l] < 0.0 { 1.0 } else { 0.0 };
                        }
                    }
                }
            }
        }
        block = end;
    }
}
