//! The lane layout: up to [`LANES`] systems side by side in structure-of-arrays form, every array
//! cache-line aligned ([`Aligned`]), and a [`Group`] built from the systems' [`Stepper`]s.

use super::split::Fused;
use super::{DenseOps, Stepper};

/// Systems integrated side by side: lane l of every array belongs to system l of the group.
pub const LANES: usize = 8;
/// One coordinate of a group: its value in each lane.
pub(super) type Lanes = [f64; LANES];

/// A cache-line-aligned value: every 64-byte vector load of the kernel then touches one cache line, not two
/// (an 8-byte-aligned `[f64; 8]` straddles lines almost always, which halves load throughput and more).
/// The speed depends on it, correctness does not: the AVX-512 kernels load and store with the unaligned
/// instructions, which cost the same as the aligned ones on an aligned address (see `avx512`).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
pub(super) struct Aligned<T>(pub(super) T);

impl<T> std::ops::Deref for Aligned<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T> std::ops::DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.0
    }
}

/// One coordinate-indexed vector of a group: entry i, lane l.
pub(super) type Coords<const N: usize> = Aligned<[Lanes; N]>;

/// The dense operators of a group, lane-interleaved.
pub(super) struct Dense<const N: usize> {
    pub(super) transition: Vec<Aligned<[[Lanes; N]; N]>>,
    pub(super) velocity_gain: Vec<Aligned<[[Lanes; N]; N]>>,
    pub(super) forcing: Vec<Coords<N>>,
}

/// The split operators of a group ([`Fused`]'s fields), lane-interleaved.
pub(super) struct SplitLanes<const N: usize> {
    pub(super) position_diag: Coords<N>,
    pub(super) position_pair: Coords<N>,
    pub(super) velocity_diag: Coords<N>,
    pub(super) velocity_pair: Coords<N>,
    pub(super) line: Coords<N>,
    pub(super) velocity_dot: Coords<N>,
    pub(super) shift: Vec<Coords<N>>,
    pub(super) mesh: Vec<Coords<N>>,
    pub(super) position_dot: Vec<Coords<N>>,
    pub(super) offset: Vec<Aligned<Lanes>>,
    pub(super) correction: Vec<Coords<N>>,
}

/// A group's backlash meshes, lane-interleaved: what classifies each lane's deflection.
pub(super) struct ContactLanes<const N: usize> {
    /// The line of action L.
    pub(super) line: Coords<N>,
    /// `L^T Qs`.
    pub(super) static_deflection: Aligned<Lanes>,
    /// b.
    pub(super) backlash: Aligned<Lanes>,
    /// The linear system's stiffness levels; the split operators are over the levels `3 l + s`.
    pub(super) levels: usize,
}

/// One step's operator rows, each lane's of its own level pair, for the contact kernels' steps whose lanes read
/// more level pairs than they select between in place: the kernels read them as they read a single pair's rows.
pub(super) struct Gathered<const N: usize> {
    pub(super) shift: Coords<N>,
    pub(super) mesh: Coords<N>,
    pub(super) position_dot: Coords<N>,
    pub(super) offset: Aligned<Lanes>,
    pub(super) correction: Coords<N>,
}

impl<const N: usize> Gathered<N> {
    /// All zero, to be filled by a kernel's gather: boxed, for the group to keep across its tiles.
    pub(super) fn boxed() -> Box<Gathered<N>> {
        let zero = Aligned([[0.0; LANES]; N]);
        Box::new(Gathered {
            shift: zero,
            mesh: zero,
            position_dot: zero,
            offset: Aligned([0.0; LANES]),
            correction: zero,
        })
    }
}

/// The operators of a group, in the form the whole batch uses.
pub(super) enum Ops<const N: usize> {
    /// `u' = P u + R v + f`.
    Dense(Dense<N>),
    /// The folded split step.
    Split(SplitLanes<N>),
    /// The folded split step of a backlash mesh, over the levels `3 l + s`, each lane in its contact state.
    Contact(SplitLanes<N>, ContactLanes<N>),
}

/// The running state of a group.
pub(super) struct State<const N: usize> {
    pub(super) weight: Aligned<Lanes>,
    pub(super) u: Coords<N>,
    pub(super) v: Coords<N>,
    pub(super) peak: Coords<N>,
    /// Each lane's contact state ([`Contact::index`](crate::dynamics::Contact::index)); drive without backlash.
    pub(super) contact: [u8; LANES],
    /// The first step whose contact state did not settle, per lane; 0 while every step settled.
    pub(super) unsettled: [usize; LANES],
    /// A contact kernel's gathered rows, made on its first tile and kept for the next (rows are gathered anew
    /// in each segment: only the buffer is kept).
    pub(super) gathered: Option<Box<Gathered<N>>>,
}

/// Up to [`LANES`] systems in structure-of-arrays form: a step for all of them is vertical fused
/// multiply-adds with no shuffles, which is what makes the batch fast.
pub(super) struct Group<const N: usize> {
    pub(super) ops: Ops<N>,
    pub(super) state: State<N>,
    /// How many lanes hold real systems (the rest repeat lane 0 with weight 0).
    pub(super) used: usize,
}

/// A stepper's dense operators, which the batch built for every stepper before it chose the dense form.
fn dense_of<const N: usize>(s: &Stepper<N>) -> &DenseOps<N> {
    s.dense().expect("a dense batch has every stepper's dense operators")
}

impl<const N: usize> Group<N> {
    /// The group of `steppers` (at most [`LANES`]) with their `weights`, in the split form if `split` (then
    /// every stepper has one; with `contact`, every stepper has a backlash mesh too) and the dense form otherwise.
    pub(super) fn new(steppers: &[Stepper<N>], weights: &[f64], split: bool, contact: bool) -> Self {
        let lane = |l: usize| if l < steppers.len() { l } else { 0 };
        let matrices = |pick: &dyn Fn(&DenseOps<N>) -> &Vec<[[f64; N]; N]>| -> Vec<Aligned<[[Lanes; N]; N]>> {
            // The batch built every stepper's dense operators before it chose the dense form.
            let pick = |s| pick(dense_of(s));
            (0..pick(&steppers[0]).len())
                .map(|m| {
                    let mut out = [[[0.0; LANES]; N]; N];
                    for (k, col) in out.iter_mut().enumerate() {
                        for (i, x) in col.iter_mut().enumerate() {
                            for (l, y) in x.iter_mut().enumerate() {
                                *y = pick(&steppers[lane(l)])[m][k][i];
                            }
                        }
                    }
                    Aligned(out)
                })
                .collect()
        };
        // One call of `pick` per lane, not per entry: a backlash group has 126 of these vectors, and a call per
        // entry was the largest part of its setup after the split check.
        let vectors = |pick: &dyn Fn(&Stepper<N>) -> [f64; N]| -> Coords<N> {
            let rows: [[f64; N]; LANES] = std::array::from_fn(|l| pick(&steppers[lane(l)]));
            Aligned(std::array::from_fn(|i| std::array::from_fn(|l| rows[l][i])))
        };
        let ops = if split {
            fn sp<const N: usize>(s: &Stepper<N>) -> &Fused<N> {
                s.split.as_ref().expect("every stepper of a split batch has one")
            }
            let lists = |pick: &dyn Fn(&Fused<N>) -> &Vec<[f64; N]>| -> Vec<Coords<N>> {
                (0..pick(sp(&steppers[0])).len()).map(|m| vectors(&|s| pick(sp(s))[m])).collect()
            };
            let offset = (0..sp(&steppers[0]).offset.len())
                .map(|m| Aligned(std::array::from_fn(|l| sp(&steppers[lane(l)]).offset[m])))
                .collect();
            let lanes = SplitLanes {
                position_diag: vectors(&|s| sp(s).position_diag),
                position_pair: vectors(&|s| sp(s).position_pair),
                velocity_diag: vectors(&|s| sp(s).velocity_diag),
                velocity_pair: vectors(&|s| sp(s).velocity_pair),
                line: vectors(&|s| sp(s).line),
                velocity_dot: vectors(&|s| sp(s).velocity_dot),
                shift: lists(&|s| &s.shift),
                mesh: lists(&|s| &s.mesh),
                position_dot: lists(&|s| &s.position_dot),
                offset,
                correction: lists(&|s| &s.correction),
            };
            if contact {
                fn cm<const N: usize>(s: &Stepper<N>) -> &super::ContactMesh<N> {
                    s.contact.as_ref().expect("every stepper of a contact batch has a backlash mesh")
                }
                let scalar = |f: &dyn Fn(&super::ContactMesh<N>) -> f64| {
                    Aligned(std::array::from_fn(|l| f(cm(&steppers[lane(l)]))))
                };
                Ops::Contact(
                    lanes,
                    ContactLanes {
                        line: vectors(&|s| cm(s).line),
                        static_deflection: scalar(&|c| c.static_deflection),
                        backlash: scalar(&|c| c.backlash),
                        levels: cm(&steppers[0]).levels,
                    },
                )
            } else {
                Ops::Split(lanes)
            }
        } else {
            Ops::Dense(Dense {
                transition: matrices(&|s| &s.transition),
                velocity_gain: matrices(&|s| &s.velocity_gain),
                forcing: {
                    (0..dense_of(&steppers[0]).forcing.len()).map(|m| vectors(&|s| dense_of(s).forcing[m])).collect()
                },
            })
        };
        let mut weight = [0.0; LANES];
        weight[..weights.len()].copy_from_slice(weights);
        let u = vectors(&|s| s.initial_displacement);
        let state_contact = match &ops {
            Ops::Contact(_, c) => super::contact::classify_lanes(c, &u),
            _ => [0; LANES],
        };
        Group {
            ops,
            state: State {
                weight: Aligned(weight),
                u,
                v: vectors(&|s| s.initial_velocity),
                peak: Aligned([[0.0; LANES]; N]),
                contact: state_contact,
                unsettled: [0; LANES],
                gathered: None,
            },
            used: steppers.len(),
        }
    }
}
