//! Property tests of the text a user gives: point files, scene files and `--set`
//! values never panic, and an error always names where the problem is.

use confluent::config::Scene;
use confluent::io::parse_point_file;
use proptest::prelude::*;

/// Lines that look like point files: headers, rows, comments, junk and huge counts.
fn point_line() -> impl Strategy<Value = String> {
    prop_oneof![
        (0u64..40, 0.1f64..20.0).prop_map(|(n, l)| format!("{n} {l}")),
        (any::<u64>(), any::<f64>()).prop_map(|(n, l)| format!("{n} {l}")),
        (any::<f64>(), any::<f64>(), any::<f64>()).prop_map(|(x, y, p)| format!("{x} {y} {p}")),
        (0.0f64..10.0, 0.0f64..10.0).prop_map(|(x, y)| format!("{x} {y} 3.8")),
        "[ -~]{0,20}",
        Just("# comment".to_string()),
        Just(String::new()),
    ]
}

fn scene_line() -> impl Strategy<Value = String> {
    let keys: &'static [&str] = &[
        "[tissue]",
        "[run]",
        "[disorder]",
        "[motility]",
        "cells = ",
        "shape_index = ",
        "steps = ",
        "dt = ",
        "kind = ",
        "sigma = ",
        "tile = ",
        "xi = ",
        "msd_every = ",
        "fit_from_step = ",
        "seed = ",
        "index = ",
        "v0 = ",
        "preferred_area = ",
    ];
    let values = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        (0.0f64..5.0).prop_map(|v| format!("{v}")),
        (0u64..300_000).prop_map(|v| v.to_string()),
        Just("\"cell\"".to_string()),
        Just("\"none\"".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        "[ -~]{0,8}",
    ];
    (prop::sample::select(keys), values).prop_map(|(k, v)| {
        if k.starts_with('[') {
            k.to_string()
        } else {
            format!("{k}{v}")
        }
    })
}

fn set_arg() -> impl Strategy<Value = String> {
    let keys: &'static [&str] = &[
        "tissue.cells",
        "tissue.shape_index",
        "run.dt",
        "run.steps",
        "disorder.kind",
        "disorder.sigma",
        "run.msd_every",
        "motility.v0",
        "run.seed",
        "tissue.bogus",
        "nodot",
        "",
    ];
    let values = prop_oneof![
        any::<f64>().prop_map(|v| format!("{v}")),
        any::<f64>().prop_map(|v| format!("{v:e}")),
        (0.0f64..1.0).prop_map(|v| format!("{v}").trim_start_matches('0').to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        "[ -~]{0,10}",
    ];
    (prop::sample::select(keys), values, any::<bool>()).prop_map(|(k, v, eq)| {
        if eq {
            format!("{k}={v}")
        } else {
            format!("{k}{v}")
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn point_files_never_panic(lines in prop::collection::vec(point_line(), 0..12)) {
        let text = lines.join("\n");
        if let Err(e) = parse_point_file(&text) {
            prop_assert!(e.line <= lines.len(), "{e} for {text:?}");
            prop_assert!(!e.message.is_empty());
        }
    }

    #[test]
    fn scene_files_never_panic(lines in prop::collection::vec(scene_line(), 0..10)) {
        let text = lines.join("\n");
        match Scene::from_toml(&text) {
            Ok(s) => {
                s.validate().unwrap();
                prop_assert_eq!(Scene::from_toml(&s.to_toml()).unwrap(), s);
            }
            Err(e) => {
                let e = format!("{e:#}");
                prop_assert!(e.contains('`') || e.starts_with("scene file"), "{e}");
            }
        }
    }

    #[test]
    fn set_values_never_panic(sets in prop::collection::vec(set_arg(), 0..5)) {
        if let Err(e) = Scene::with_overrides("", &sets) {
            let e = format!("{e:#}");
            // Names the key (a --set or a scene key) or the malformed argument.
            prop_assert!(e.contains("--set") || e.contains('`'), "{e}");
        }
    }

    /// A time step written in any way a number can be written is read as that number.
    #[test]
    fn numbers_read_as_written(dt in 1e-6f64..0.004) {
        for text in [format!("{dt}"), format!("{dt:e}"), format!("{dt}").trim_start_matches('0').to_string()] {
            let s = Scene::with_overrides("", &[format!("run.dt={text}")]).unwrap();
            prop_assert_eq!(s.run.dt, dt);
        }
    }
}
