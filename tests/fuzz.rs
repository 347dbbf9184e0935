//! Fuzzing on stable Rust: every decoder and parser a user's files reach, fed mutated seeds for a
//! bounded time (`FUZZ_SECONDS` per target, default 2; `tests/fuzz.sh TARGET|all SECONDS` for longer
//! runs under a memory limit). A panic or a hang fails the target and leaves its input in
//! `out/fuzz/crashes/TARGET/`; committed inputs under `tests/fuzz/regressions/TARGET/` are replayed on
//! every run and must give `Ok` or `Err`.

#[path = "fuzz/case.rs"]
mod case;
#[path = "fuzz/fields.rs"]
mod fields;
#[path = "fuzz/mutate.rs"]
mod mutate;
#[path = "fuzz/runner.rs"]
mod runner;
#[path = "fuzz/seeds.rs"]
mod seeds;
#[path = "fuzz/targets.rs"]
mod targets;

/// One `#[test]` per target, so that `cargo test --test fuzz -- --exact bop` fuzzes one.
macro_rules! targets {
    ($($name:ident),* $(,)?) => {
        const TESTED: &[&str] = &[$(stringify!($name)),*];
        $(
            #[test]
            fn $name() {
                let target = targets::ALL
                    .iter()
                    .find(|t| t.name == stringify!($name))
                    .expect("a target of that name");
                runner::fuzz(target);
            }
        )*
    };
}

targets!(
    decode_rgb,
    decode_mask,
    decode_depth,
    upload,
    bop,
    config,
    pairs,
    phone,
    phone_zip,
    exif,
    segment,
    mesh,
    bundle,
    video,
    model,
    link,
);

#[test]
fn every_target_has_a_test_and_seeds() {
    let names: Vec<&str> = targets::ALL.iter().map(|t| t.name).collect();
    assert_eq!(names, TESTED);
    let seeded: Vec<&str> = seeds::all().iter().map(|(t, _)| *t).collect();
    assert_eq!(seeded, TESTED);
}

#[test]
fn a_case_survives_its_file_and_a_seed_remakes_its_mutation() {
    let seeds: Vec<case::Case> = seeds::all()
        .into_iter()
        .flat_map(|(_, s)| s.into_iter().map(|(_, c)| c))
        .collect();
    for c in &seeds {
        assert_eq!(&case::Case::decode(&c.encode()).expect("decodes"), c);
    }
    let make = |seed| {
        mutate::mutated(
            &seeds,
            &mut refpose::geometry::rotation::SplitMix64::new(seed),
        )
    };
    assert_eq!(make(7), make(7));
}

/// Rewrites `tests/fuzz/corpus/` from the generator (`tests/fuzz.sh seeds`).
#[test]
#[ignore = "writes the committed corpus: tests/fuzz.sh seeds"]
fn write_seeds() {
    seeds::write_corpus();
}

/// The harness itself: a target that panics on every input fails, naming the panic and its input.
#[test]
#[should_panic(expected = "FUZZ FAILURE target=config (seed)")]
fn a_panicking_target_is_reported_with_its_input() {
    runner::fuzz(&runner::Target {
        name: "config",
        run: |case| panic!("planted panic on {} parts", case.parts.len()),
    });
}
