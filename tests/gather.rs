//! `ceslam::eval::gather`: runs in threads sharing one evaluator get their own costs, scored
//! together.

use ceslam::config::{Config, CostKind};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::gather::Gather;
use ceslam::eval::{Evaluator, SectorProblem};
use ceslam::mission::{Run, Scenario};

/// A small sector problem after a short coast.
fn problem(seed: u64) -> SectorProblem {
    let mut c = Config {
        seed,
        ..Default::default()
    };
    c.landmarks.count = 6;
    c.planner.cost = CostKind::Tcm;
    let scenario = Scenario::new(&c).unwrap();
    let mut run = Run::new(&c, &scenario);
    run.coast(&c, &scenario, 20);
    SectorProblem::new(&c, &scenario.params, 1, run.belief()).unwrap()
}

/// Four clients in four threads, each scoring batches of its own problem, get the costs
/// a lone evaluator gives, and their batches were scored together (fewer calls than
/// requests). A client that leaves early does not hold the others up.
#[test]
fn clients_get_their_own_costs_and_are_scored_together() {
    let problems: Vec<SectorProblem> = (1..=4).map(problem).collect();
    let m = problems[0].boxes;
    let batch = |i: usize, it: u32| -> Vec<f64> {
        (0..8 * m)
            .map(|k| 1e-6 * ceslam::math::sin((k as f64 + 1.0) * (i as f64 + 1.0) + f64::from(it)))
            .collect()
    };
    let mut alone = CpuEvaluator::new(Precision::F64, 1).unwrap();
    let expected: Vec<Vec<Vec<f64>>> = (0..4)
        .map(|i| {
            (0..=i as u32)
                .map(|it| {
                    let mut c = vec![0.0; 8];
                    alone
                        .evaluate(&problems[i], it, &batch(i, it), &mut c)
                        .unwrap();
                    c
                })
                .collect()
        })
        .collect();
    let gather = Gather::new(Box::new(CpuEvaluator::new(Precision::F64, 1).unwrap()), 4);
    let got: Vec<Vec<Vec<f64>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|i| {
                let mut client = gather.client();
                let p = &problems[i];
                scope.spawn(move || {
                    // Client i scores i + 1 batches, then leaves.
                    (0..=i as u32)
                        .map(|it| {
                            let mut c = vec![0.0; 8];
                            client.evaluate(p, it, &batch(i, it), &mut c).unwrap();
                            c
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (g, e) in got.iter().zip(&expected) {
        for (a, b) in g.iter().zip(e) {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a), bits(b));
        }
    }
    let (calls, requests) = gather.calls();
    assert_eq!(requests, 1 + 2 + 3 + 4);
    assert_eq!(
        calls, 4,
        "the first batches of all four together, then three, two, one"
    );
}

/// Evaluators say which path they are by type, not only in words: a CPU evaluator its
/// precision and threads, a gather the kind of the evaluator it shares.
#[test]
fn evaluators_report_their_kind() {
    use ceslam::eval::EvaluatorKind;
    let cpu = CpuEvaluator::new(Precision::F32, 2).unwrap();
    let kind = EvaluatorKind::Cpu {
        precision: Precision::F32,
        threads: 2,
    };
    assert_eq!(cpu.kind(), kind);
    let gather = Gather::new(Box::new(cpu), 1);
    let client = gather.client();
    assert_eq!(client.kind(), kind);
    assert!(client.describe().starts_with("cpu (f32, 2 threads, "));
}
