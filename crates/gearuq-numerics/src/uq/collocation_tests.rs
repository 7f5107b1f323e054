//! Collocation's results do not depend on the thread count: its blocks, their order and the statistics' pass
//! over them are fixed by the rule.

use crate::uq::qoi::{Output, Request, Window};
use crate::uq::test_gear::{paper_gear, ALL_COORDINATES, RADIUS_AT_10_PERCENT};
use crate::uq::{solve_with, Method, Problem, SolverOutput, Unattended};

fn bits(out: &SolverOutput) -> Vec<u64> {
    let series = out.series.iter().chain(&out.derived).flat_map(|s| s.mean.iter().chain(&s.std));
    series.copied().chain(out.error_estimate).chain(out.contact_probability).map(f64::to_bits).collect()
}

#[test]
fn collocation_gives_the_same_bits_on_one_two_and_three_threads() {
    let (model, sched) = paper_gear(10);
    let problem =
        Problem { system: &model, inputs: &RADIUS_AT_10_PERCENT, schedule: &sched, outputs: &ALL_COORDINATES };
    // 40 nodes and 39: two blocks each, the second a part one; a derived output and the contact check too.
    let request = Request {
        outputs: vec![Output::Dte],
        contact_window: Some(Window::default_for(10, 100)),
        ..Request::default()
    };
    let method = Method::Collocation { nodes: 40 };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| solve_with(&problem, &method, &request, &Unattended).unwrap())
    };
    let one = run(1);
    assert_eq!(one.runs, 79);
    assert_eq!(one.derived.len(), 1);
    assert!(one.series.iter().all(|s| s.std.iter().skip(1).all(|&x| x > 0.0)));
    for threads in [2, 3] {
        assert_eq!(bits(&run(threads)), bits(&one), "{threads} threads");
    }
}
