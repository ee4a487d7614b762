//! Errors of the crates underneath are `source()`s of the library's error, not copies in its
//! message: the chain is there for a caller to walk, and the text the binary prints names each
//! part once.

use std::error::Error as _;
use std::path::{Path, PathBuf};

use ceslam::{Config, Error};

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("errors-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The source of `e`, which must be there.
fn source(e: &Error) -> &(dyn std::error::Error + 'static) {
    e.source()
        .unwrap_or_else(|| panic!("no source under `{e}`"))
}

#[test]
fn a_toml_error_is_the_source_of_a_configuration_error() {
    let e = Config::from_toml("[planner]\ncandidates = [3\n", Path::new("f.toml")).unwrap_err();
    assert!(matches!(e, Error::ConfigParse { .. }), "{e:?}");
    let toml = source(&e);
    assert!(toml.downcast_ref::<toml::de::Error>().is_some(), "{toml:?}");
    // The message says where, the source what; the report joins them, each once.
    let (message, detail) = (e.to_string(), toml.to_string());
    assert!(
        message.starts_with("cannot read configuration f.toml"),
        "{message}"
    );
    let report = e.report();
    assert_eq!(report, format!("{message}: {}", detail.trim_end()));
    // What the binary prints (anyhow's `{:#}`) is the same chain.
    let printed = format!("{:#}", anyhow::Error::from(e));
    assert_eq!(printed.trim_end(), report);
}

/// An unknown key is the one parse error the tool explains itself: the closest keys instead of
/// the parser's list of the section's fields, once.
#[test]
fn an_unknown_key_is_named_with_the_closest_keys() {
    let e = Config::from_toml("[planner]\ncandidatez = 3\n", Path::new("f.toml")).unwrap_err();
    assert!(matches!(e, Error::ConfigParse { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "cannot read configuration f.toml: key `planner.candidatez`"
    );
    let report = e.report();
    assert!(
        report.ends_with(
            "unknown field `candidatez`; did you mean `planner.candidates`? `ceslam config` lists every key"
        ),
        "{report}"
    );
    assert_eq!(report.matches("unknown field").count(), 1, "{report}");
    assert!(!report.contains("expected one of"), "{report}");
}

#[test]
fn a_spec_that_is_not_toml_keeps_the_parser_error() {
    let e = ceslam::study::StudySpec::parse("kind = \"orbit\"\nseeds = 1\n", Path::new("s.toml"))
        .unwrap_err();
    assert!(source(&e).downcast_ref::<toml::de::Error>().is_some());
    assert_eq!(e.to_string(), "study spec s.toml: key `kind`");
    assert!(e.report().contains("`mission`"), "{}", e.report());
    // A rule of the spec itself has no parser error under it.
    let e = ceslam::study::StudySpec::parse("kind = \"mission\"\nseeds = 0\n", Path::new("s.toml"))
        .unwrap_err();
    assert!(e.source().is_none(), "{e:?}");
}

#[test]
fn json_and_csv_errors_are_the_sources_of_store_errors() {
    let dir = scratch("store");
    std::fs::write(dir.join("study.json"), "{ not json").unwrap();
    let e = ceslam::study::StoreData::read(&dir).unwrap_err();
    assert!(matches!(e, Error::Store { .. }), "{e:?}");
    assert!(source(&e).downcast_ref::<serde_json::Error>().is_some());
    assert!(!e.to_string().contains("key must be a string"), "{e}");

    // A run folder's CSV file with a ragged row, read for a figure.
    let csv = dir.join("ragged.csv");
    std::fs::write(&csv, "a,b\n1,2\n3\n").unwrap();
    let e = ceslam::plot::data::Table::read(&csv).unwrap_err();
    assert!(source(&e).downcast_ref::<csv::Error>().is_some(), "{e:?}");
    assert!(e.report().starts_with("plot: "), "{}", e.report());

    // The OS error of an Io error is part of its message, not a source (printed once).
    let e = Config::from_file(&dir.join("missing.toml")).unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.source().is_none(),
        "{e:?}"
    );
}
