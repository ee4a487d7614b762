//! Tests of the study spec: parsing, the grid, run ids, shards and the hash.

use super::*;

fn parse(text: &str) -> Result<StudySpec> {
    StudySpec::parse(text, Path::new("t.toml"))
}

#[test]
fn grid_order_ids_and_values() {
    let s = parse(
        "kind = \"mission\"\nseeds = 2\nfirst_seed = 5\n\
         [[sweep]]\nkey = \"planner.cost\"\nvalues = [\"tuo\", \"tcm\"]\n\
         [[sweep]]\nkey = \"planner.elite_fraction\"\nrange = { from = 0.1, to = 0.3, step = 0.1 }\n\
         [[sweep]]\nkey = \"planner.candidates\"\nlinspace = [100, 400, 4]\n",
    )
    .unwrap();
    assert_eq!(s.grid_points(), 2 * 3 * 4);
    assert_eq!(s.runs(), 48);
    assert_eq!(s.labels(0), ["tuo", "0.1", "100"]);
    assert_eq!(s.labels(5), ["tuo", "0.2", "200"]);
    assert_eq!(s.labels(23), ["tcm", "0.3", "400"]);
    assert_eq!(s.run_of(11), (5, 6));
    let c = s.config(23, 6).unwrap();
    assert_eq!(c.planner.candidates, 400);
    assert_eq!(c.planner.elite_fraction, 0.3);
    assert_eq!(c.seed, 6);
}

#[test]
fn arrays_whole_and_by_element() {
    let s = parse(
        "kind = \"mission\"\nseeds = 1\n[config]\nplanner.candidates = 50\n\
         [[sweep]]\nkey = \"truth.measurement_sigma\"\nvalues = [[0.01, 0.01, 0.01]]\n\
         [[sweep]]\nkey = \"filter.measurement_sigma[1]\"\nvalues = [0.02, 0.03]\n",
    )
    .unwrap();
    let c = s.config(1, 1).unwrap();
    assert_eq!(c.truth.measurement_sigma, [0.01; 3]);
    assert_eq!(c.filter.measurement_sigma, [0.005, 0.03, 0.005]);
    assert_eq!(c.planner.candidates, 50);
    assert_eq!(s.labels(0)[0], "[0.01;0.01;0.01]");
}

#[test]
fn errors_name_the_key_value_and_rule() {
    let e = parse(
        "kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.candidatez\"\nvalues = [1]\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("planner.candidatez") && e.contains("planner.candidates"),
        "{e}"
    );
    let e = parse("kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.5, 1.5]\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("planner.elite_fraction") && e.contains("1.5") && e.contains("<= 1"),
        "{e}"
    );
    let e = parse("kind = \"orbit\"\nseeds = 1\n").unwrap_err().report();
    assert!(e.contains("mission") && e.contains("sector"), "{e}");
    let e = parse("kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"seed\"\nvalues = [1]\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("first_seed"), "{e}");
    // Sectors are numbered from the mission's start: 0 to 5 are the recognition orbit's, 12
    // the second optimisation orbit's.
    for bad in [0, 5, 12] {
        let e = parse(&format!("kind = \"sector\"\nseeds = 1\nsector = {bad}\n"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("`sector` = {bad}")) && e.contains("6 to 11"),
            "{e}"
        );
    }
    assert!(parse("kind = \"sector\"\nseeds = 1\nsector = 11\n").is_ok());
    for bad in ["0", "1", "1.5", "-0.2", "nan"] {
        let e = parse(&format!(
            "kind = \"mission\"\nseeds = 1\nconfidence = {bad}\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("`confidence`") && e.contains("strictly between 0 and 1"),
            "{e}"
        );
    }
}

#[test]
fn hash_ignores_formatting_but_not_content() {
    let a = parse("kind = \"mission\"\nseeds = 2\n").unwrap();
    let b = parse("# comment\nkind   = \"mission\"\n\nseeds = 2\n").unwrap();
    let c = parse("kind = \"mission\"\nseeds = 3\n").unwrap();
    assert_eq!(a.hash(), b.hash());
    assert_ne!(a.hash(), c.hash());
    // The default level is left out of the identity (older stores keep their hash); any
    // other level is part of it.
    let d = parse("kind = \"mission\"\nseeds = 2\nconfidence = 0.95\n").unwrap();
    let e = parse("kind = \"mission\"\nseeds = 2\nconfidence = 0.9\n").unwrap();
    assert_eq!(a.hash(), d.hash());
    assert_ne!(a.hash(), e.hash());
    assert_eq!(e.identity()["confidence"], 0.9);
}
/// Two arms (expected; sampled with 4 samples) crossed with a sweep of the candidates.
const ARMS: &str = "kind = \"mission\"\nseeds = 2\nfirst_seed = 3\n\
    [config]\nplanner.candidates = 50\n\
    [[arm]]\nname = \"expected\"\nset = { \"planner.rollout\" = \"expected\" }\n\
    [[arm]]\nname = \"sampled-crn\"\nset = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 4 }\n\
    [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n";

#[test]
fn arms_are_the_first_slowest_axis_crossed_with_the_sweep() {
    let s = parse(ARMS).unwrap();
    assert_eq!(s.arms.len(), 2);
    assert_eq!(s.axes.len(), 2);
    assert_eq!(s.axes[0].key, ARM_KEY);
    assert_eq!(s.grid_points(), 4);
    assert_eq!(s.runs(), 8);
    assert_eq!(s.labels(0), ["expected", "0.1"]);
    assert_eq!(s.labels(1), ["expected", "0.2"]);
    assert_eq!(s.labels(2), ["sampled-crn", "0.1"]);
    assert_eq!(s.labels(3), ["sampled-crn", "0.2"]);
    assert_eq!(s.run_of(5), (2, 4));
    let default_samples = Config::default().planner.samples;
    assert_ne!(default_samples, 4);
    for g in 0..4 {
        let c = s.config(g, 9).unwrap();
        let sampled = g >= 2;
        assert_eq!(
            c.planner.rollout,
            if sampled {
                crate::config::RolloutMode::Sampled
            } else {
                crate::config::RolloutMode::Expected
            }
        );
        assert_eq!(c.planner.samples, if sampled { 4 } else { default_samples });
        assert_eq!(c.planner.elite_fraction, [0.1, 0.2][g as usize % 2]);
        assert_eq!(c.planner.candidates, 50, "the base is kept");
        assert_eq!(c.seed, 9);
    }
    // The identity records the arms; the values as the key's type.
    let id = s.identity();
    assert_eq!(id["arms"][1]["name"], "sampled-crn");
    assert_eq!(id["arms"][1]["set"]["planner.samples"], 4);
    assert_eq!(id["axes"][0]["key"], "arm");
    assert_eq!(id["axes"][0]["values"][1], "sampled-crn");
}

#[test]
fn arms_alone_nested_tables_arrays_elements_and_left_out_keys() {
    let s = parse(
        "kind = \"mission\"\nseeds = 1\n\
         [[arm]]\nname = \"base\"\n\
         [[arm]]\nname = \"cvar_0.25\"\n[arm.set]\nplanner.rollout = \"sampled\"\nplanner.risk = \"cvar\"\nplanner.cvar_alpha = 0.25\n\
         \"planner.elite_fraction\" = 1\n\
         [[arm]]\nname = \"noisy+\"\nset = { \"truth.measurement_sigma\" = [0.01, 0.01, 0.01], \"filter.measurement_sigma[1]\" = 0.03 }\n",
    )
    .unwrap();
    assert_eq!(s.grid_points(), 3);
    assert_eq!(s.labels(1), ["cvar_0.25"]);
    let d = Config::default();
    let c = s.config(0, 1).unwrap();
    assert_eq!(c.planner.risk, d.planner.risk);
    assert_eq!(c.truth.measurement_sigma, d.truth.measurement_sigma);
    let c = s.config(1, 1).unwrap();
    assert_eq!(c.planner.risk, crate::config::RiskForm::Cvar);
    assert_eq!(c.planner.cvar_alpha, 0.25);
    assert_eq!(c.planner.elite_fraction, 1.0);
    // An integer where a number is wanted is a number, as with --set.
    let set = &s.arms[1].set;
    let keys: Vec<&str> = set.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        keys,
        [
            "planner.cvar_alpha",
            "planner.risk",
            "planner.rollout",
            "planner.elite_fraction"
        ]
    );
    assert_eq!(set[3].1, toml::Value::Float(1.0));
    let c = s.config(2, 1).unwrap();
    assert_eq!(c.truth.measurement_sigma, [0.01; 3]);
    let mut sigma = d.filter.measurement_sigma;
    sigma[1] = 0.03;
    assert_eq!(c.filter.measurement_sigma, sigma);
    assert!(s.arms[0].set.is_empty());
}

#[test]
fn arm_errors_name_the_arm_and_what_is_allowed() {
    let arm = |body: &str| format!("kind = \"mission\"\nseeds = 1\n{body}");
    let cases: &[(&str, &[&str])] = &[
        (
            "[[arm]]\nset = { \"planner.samples\" = 4 }\n",
            &["arm 1", "has no `name`", "letters, digits"],
        ),
        (
            "[[arm]]\nname = \"a\"\n[[arm]]\nname = \"\"\n",
            &["arm 2", "empty `name`", "letters, digits"],
        ),
        (
            "[[arm]]\nname = \"a\"\n[[arm]]\nname = \"b\"\n[[arm]]\nname = \"a\"\n",
            &["arm name `a` is used twice (arms 1 and 3)", "a different name per arm"],
        ),
        (
            "[[arm]]\nname = \"two words\"\n",
            &["\"two words\" is not a plain word", "`_`, `.`, `+`, `-`"],
        ),
        (
            "[[arm]]\nname = \"a,b\"\n",
            &["\"a,b\" is not a plain word"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"planner.candidatez\" = 4 }\n",
            &[
                "arm `x`",
                "`planner.candidatez` is not a configuration key",
                "did you mean `planner.candidates`?",
                "`ceslam config` lists every key",
            ],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { planner = 4 }\n",
            &["arm `x`", "`planner` is not a configuration key"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { seed = 4 }\n",
            &["arm `x` sets `seed`", "`seeds` and `first_seed`"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"planner.samples\" = 4, planner = { samples = 5 } }\n",
            &["arm `x` sets `planner.samples` twice", "each key once"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"filter.measurement_sigma\" = [0.1, 0.1, 0.1], \"filter.measurement_sigma[0]\" = 0.2 }\n",
            &["arm `x` sets `filter.measurement_sigma[0]` twice"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"planner.candidates\" = 4 }\n\
             [[sweep]]\nkey = \"planner.candidates\"\nvalues = [10, 20]\n",
            &["`planner.candidates` is set by arm `x` and swept", "not both"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"filter.measurement_sigma[1]\" = 0.02 }\n\
             [[sweep]]\nkey = \"filter.measurement_sigma\"\nvalues = [[0.1, 0.1, 0.1]]\n",
            &["`filter.measurement_sigma[1]` is set by arm `x` and swept"],
        ),
        (
            "[[arm]]\nname = \"x\"\n[[sweep]]\nkey = \"arm\"\nvalues = [\"x\"]\n",
            &["sweep key `arm` is the arms' axis", "allowed: configuration keys"],
        ),
        (
            "[[sweep]]\nkey = \"arm\"\nvalues = [\"x\"]\n",
            &["sweep key `arm` is the arms' axis"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"planner.candidates\" = \"many\" }\n",
            &["arm `x`", "planner.candidates", "many", "allowed: an integer"],
        ),
        (
            "[[arm]]\nname = \"x\"\nset = { \"planner.elite_fraction\" = 1.5 }\n",
            &["arm = x", "planner.elite_fraction", "1.5", "<= 1"],
        ),
        (
            "[[arm]]\nname = \"x\"\nsets = { \"planner.samples\" = 4 }\n",
            &["sets"],
        ),
    ];
    for (body, needles) in cases {
        let e = parse(&arm(body)).unwrap_err().report();
        for n in *needles {
            assert!(e.contains(n), "`{n}` not in: {e}\n(spec: {body})");
        }
    }
}

#[test]
fn a_set_of_a_key_an_arm_sets_is_refused() {
    let sets = |s: &[&str]| -> Vec<String> { s.iter().map(|x| x.to_string()).collect() };
    let e = StudySpec::parse_with_sets(ARMS, Path::new("t.toml"), &sets(&["planner.samples=4"]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--set planner.samples=4")
            && e.contains("`planner.samples` is set by arm `sampled-crn`"),
        "{e}"
    );
    let e = StudySpec::parse_with_sets(
        ARMS,
        Path::new("t.toml"),
        &sets(&["planner.elite_fraction=0.3"]),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("sweep key"), "{e}");
    // A key no arm sets goes into the base of every arm.
    let s = StudySpec::parse_with_sets(ARMS, Path::new("t.toml"), &sets(&["planner.iterations=3"]))
        .unwrap();
    assert!((0..4).all(|g| s.config(g, 1).unwrap().planner.iterations == 3));
}

#[test]
fn specs_without_arms_keep_their_hash_and_arms_are_part_of_it() {
    // Computed before arms existed: a spec without arms hashes as it did.
    let a = parse("kind = \"mission\"\nseeds = 2\n").unwrap();
    assert_eq!(
        a.hash(),
        "0e3b9b0bf64fc72ee73f4035c71478286dc2b423832c071f3540bc4d87d8f312"
    );
    let b = parse(
        "kind = \"mission\"\nseeds = 3\nfirst_seed = 5\n[config]\nplanner.candidates = 50\n\
         [[sweep]]\nkey = \"planner.rollout\"\nvalues = [\"expected\", \"sampled\"]\n\
         [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n",
    )
    .unwrap();
    assert_eq!(
        b.hash(),
        "4baf6dd3d752b530aff8860a5fa4fc6a87ea7c72ddb0a24ffa0006d37748cb7f"
    );
    assert!(a.identity().get("arms").is_none());
    // Arms: their names, their order and their values count; the formatting does not.
    let arms = parse(ARMS).unwrap();
    let same = parse(&ARMS.replace(
        "set = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 4 }",
        "set.planner.rollout = \"sampled\"\nset.planner.samples = 4",
    ))
    .unwrap();
    assert_eq!(arms.hash(), same.hash());
    for changed in [
        ARMS.replace("\"expected\" }", "\"sampled\" }"),
        ARMS.replace("= 4", "= 8"),
        ARMS.replace("sampled-crn", "sampled"),
        ARMS.replace("name = \"expected\"", "name = \"expected2\""),
    ] {
        assert_ne!(arms.hash(), parse(&changed).unwrap().hash(), "{changed}");
    }
    // The arms in the other order.
    let swapped = "kind = \"mission\"\nseeds = 2\nfirst_seed = 3\n\
        [config]\nplanner.candidates = 50\n\
        [[arm]]\nname = \"sampled-crn\"\nset = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 4 }\n\
        [[arm]]\nname = \"expected\"\nset = { \"planner.rollout\" = \"expected\" }\n\
        [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n";
    assert_ne!(arms.hash(), parse(swapped).unwrap().hash());
}
