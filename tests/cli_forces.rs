//! `confluent forces`: output format, precision, and error messages.

use confluent::cli::forces_report;
use confluent_core::Moduli;
use confluent_suite::{Points, Rng};

fn parse(report: &str) -> (Vec<[f64; 4]>, f64) {
    let mut rows = Vec::new();
    let mut energy = f64::NAN;
    for line in report.lines() {
        if let Some(e) = line.strip_prefix("# E ") {
            energy = e.parse().unwrap();
        } else {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|s| s.parse().unwrap())
                .collect();
            rows.push([v[0], v[1], v[2], v[3]]);
        }
    }
    (rows, energy)
}

#[test]
fn shipped_example_is_a_perfect_hexagonal_tissue() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/data/hex64.txt"
    ))
    .unwrap();
    let (rows, energy) = parse(&forces_report(&text, "hex64", Moduli::default()).unwrap());
    assert_eq!(rows.len(), 64);
    let p = (8.0 * 3f64.sqrt()).sqrt();
    for r in &rows {
        assert!((r[0] - 1.0).abs() < 1e-13 && (r[1] - p).abs() < 1e-13);
        assert!(r[2].abs() < 1e-12 && r[3].abs() < 1e-12);
    }
    assert!((energy - 64.0 * (p - 3.8).powi(2)).abs() < 1e-10);
}

/// Finite inputs whose energy overflows are refused, never printed as NaN.
#[test]
fn overflowing_results_are_refused() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/data/hex64.txt"
    ))
    .unwrap();
    for m in [
        Moduli {
            area: 1e308,
            ..Moduli::default()
        },
        Moduli {
            perimeter: 1e308,
            ..Moduli::default()
        },
        Moduli {
            preferred_area: 1e300,
            ..Moduli::default()
        },
    ] {
        let e = format!("{:#}", forces_report(&text, "hex64", m).unwrap_err());
        assert!(e.contains("overflow"), "{m:?}: {e}");
    }
}

/// The printed numbers are the library's numbers to the last bit.
#[test]
fn output_round_trips_exactly() {
    let mut rng = Rng::new(31);
    let p = Points::hexagonal(16, 12).jitter(0.3, &mut rng);
    let mut text = format!(
        "# shaken lattice\n{} {} {}\n",
        p.len(),
        p.bx.lx(),
        p.bx.ly()
    );
    for i in 0..p.len() {
        text.push_str(&format!(
            "{} {} {}\n",
            p.x[i],
            p.y[i],
            3.7 + 0.01 * i as f64
        ));
    }
    let moduli = Moduli {
        area: 1.3,
        perimeter: 0.7,
        preferred_area: 0.9,
    };
    let (rows, energy) = parse(&forces_report(&text, "t", moduli).unwrap());
    let mut t = confluent::Tissue::new(
        p.bx,
        p.x.clone(),
        p.y.clone(),
        (0..p.len()).map(|i| 3.7 + 0.01 * i as f64).collect(),
        moduli,
    )
    .unwrap();
    let e = t.evaluate().unwrap();
    assert_eq!(energy.to_bits(), e.to_bits());
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0].to_bits(), t.cells.area[i].to_bits());
        assert_eq!(r[1].to_bits(), t.cells.perimeter[i].to_bits());
        assert_eq!(r[2].to_bits(), t.cells.fx[i].to_bits());
        assert_eq!(r[3].to_bits(), t.cells.fy[i].to_bits());
    }
}

#[test]
fn errors_name_the_problem() {
    let err = |text: &str| {
        format!(
            "{:#}",
            forces_report(text, "in.txt", Moduli::default()).unwrap_err()
        )
    };
    assert!(err("").contains("empty input"));
    assert!(err("17 4\n0 0\n").contains("line 2"));
    assert!(err("2 4\n0 0 3\n1 nan 3\n").contains("line 3: y `nan` is not finite"));
    assert!(err("3 4\n0 0 3\n1 1 3\n2 2 3\n").contains("too few"));
    let mut dup = String::from("# dup\n20 4.5\n");
    for i in 0..19 {
        dup.push_str(&format!(
            "{} {} 3.8\n",
            (i % 5) as f64 * 0.9 + 0.1,
            (i / 5) as f64 * 1.1 + 0.2
        ));
    }
    dup.push_str("0.1 0.2 3.8\n");
    let e = err(&dup);
    assert!(e.contains("lines 3 and 22 coincide"), "{e}");
    // 40 cells crowded into one corner of a wide box.
    let mut crowded = String::from("40 50\n");
    for i in 0..40 {
        crowded.push_str(&format!(
            "{} {} 3.8\n",
            (i % 6) as f64 + 0.05 * (i % 4) as f64,
            (i / 6) as f64 + 0.07 * (i % 3) as f64
        ));
    }
    let e = err(&crowded);
    assert!(
        e.contains("Delaunay neighbours across half the box or more") && !e.contains("too few"),
        "{e}"
    );
}

/// Random garbage, truncations and mutations of a valid file never panic: they
/// either parse (and evaluate) or give an error message.
#[test]
fn mangled_inputs_never_panic() {
    let valid = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/data/hex64.txt"
    ))
    .unwrap();
    let mut rng = Rng::new(77);
    let alphabet: Vec<char> = "0123456789.-+eE nan inf#\n\t".chars().collect();
    for case in 0..400 {
        let mut text: Vec<char> = valid.chars().collect();
        match case % 4 {
            0 => text.truncate(rng.below(text.len())),
            1 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(text.len());
                    text[i] = alphabet[rng.below(alphabet.len())];
                }
            }
            2 => {
                let i = rng.below(text.len());
                text.insert(i, alphabet[rng.below(alphabet.len())]);
            }
            _ => {
                text = (0..rng.below(200))
                    .map(|_| alphabet[rng.below(alphabet.len())])
                    .collect()
            }
        }
        let text: String = text.into_iter().collect();
        let result = std::panic::catch_unwind(|| {
            forces_report(&text, "mangled", Moduli::default()).map(|_| ())
        });
        let outcome = result.unwrap_or_else(|_| panic!("case {case} panicked on {text:?}"));
        if let Err(e) = outcome {
            // Names the file, then the line or the file-level problem.
            let m = format!("{e:#}");
            let named = [
                "line ",
                "announces",
                "empty input",
                "coincide",
                "spans half the box",
                "spacing",
                "too few",
            ];
            assert!(
                m.starts_with("in mangled") && named.iter().any(|w| m.contains(w)),
                "case {case}: {m}"
            );
        }
    }
}

/// The host path (arrays, as the bindings call it) gives the file path's bits, and
/// names cells by index where the file path names lines.
#[test]
fn arrays_give_the_file_bits() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/data/hex64.txt"
    ))
    .unwrap();
    let input = confluent::io::parse_point_file(&text).unwrap();
    let (lx, ly) = (input.bx.lx(), input.bx.ly());
    let x = input.x.clone();
    let f = confluent::forces::compute_arrays(&x, &input.y, &input.p0, lx, Some(ly), 1.0, 1.0, 1.0)
        .unwrap();
    let mut report = String::new();
    for i in 0..f.area.len() {
        report.push_str(&format!(
            "{} {} {} {}\n",
            confluent::io::fmt_f64(f.area[i]),
            confluent::io::fmt_f64(f.perimeter[i]),
            confluent::io::fmt_f64(f.fx[i]),
            confluent::io::fmt_f64(f.fy[i])
        ));
    }
    report.push_str(&format!("# E {}\n", confluent::io::fmt_f64(f.energy)));
    assert_eq!(
        report,
        forces_report(&text, "hex64", Moduli::default()).unwrap()
    );
    let mut dup = input.x.clone();
    dup[5] = dup[2];
    let mut y = input.y.clone();
    y[5] = y[2];
    let e = confluent::forces::compute_arrays(&dup, &y, &input.p0, lx, Some(ly), 1.0, 1.0, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cells 2 and 5 coincide"), "{e}");
    let e = confluent::forces::compute_arrays(&x, &y[1..], &input.p0, lx, None, 1.0, 1.0, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("one length"), "{e}");
    let e = confluent::forces::compute_arrays(&x, &y, &input.p0, lx, None, -1.0, 1.0, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("ka must be"), "{e}");
}
