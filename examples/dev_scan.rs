// Scan peak dynamic response of x1 against the radius multiplier (development aid).
use gearuq::dynamics::integrate;
use gearuq::model::{gear_system, schedule, Parameter, ParameterSet, TimeGrid};
fn main() {
    let periods: u32 = std::env::args().nth(1).map_or(20, |s| s.parse().unwrap());
    for i in 0..=80 {
        let s = 0.6 + 0.01 * i as f64;
        let mut p = ParameterSet::guerine2015();
        p.set(Parameter::WheelRadius, s);
        let sys = gear_system(&p).unwrap();
        let sch = schedule(&p, TimeGrid { mesh_periods: periods, steps_per_period: 100 });
        match integrate(&sys, &sch) {
            Ok(q) => {
                let peak = q.iter().map(|v| v[0].abs()).fold(0.0, f64::max);
                let last = q.iter().rev().take(100).map(|v| v[0].abs()).fold(0.0, f64::max);
                println!("s={s:.2} peak x1 {peak:.3e} last-period {last:.3e}  Qs {:.3e}", sys.reference.amax());
            }
            Err(e) => println!("s={s:.2} {e}"),
        }
    }
}
