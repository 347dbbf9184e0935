//! Candidate samplers: the paper sampler against the oracle, and the coverage of both samplers.

mod common;

use refpose::geometry::sampler::{coverage, paper_candidates, sunflower_rays, uniform_grid};

#[test]
fn paper_sampler_matches_the_oracle() {
    let Some(oracles) = common::shared_oracles() else {
        return;
    };
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(oracles.join("init_candidates.json")).expect("read"))
            .expect("json");
    let cands = paper_candidates();
    assert_eq!(
        cands.len() as u64,
        v["total_candidates"].as_u64().expect("total")
    );
    let rays = sunflower_rays();
    for (i, want) in v["rays_first3"]
        .as_array()
        .expect("rays")
        .iter()
        .enumerate()
    {
        for c in 0..3 {
            let w = want[c].as_f64().expect("num");
            assert!(
                (rays[i][c] - w).abs() < 1e-5,
                "ray {i}[{c}]: {} vs {w}",
                rays[i][c]
            );
        }
    }
    let map = v["candidates"].as_object().expect("candidates");
    assert!(map.len() >= 10);
    for (key, rows) in map {
        let m = cands[key.parse::<usize>().expect("index")];
        for r in 0..3 {
            for c in 0..3 {
                let want = rows[r][c].as_f64().expect("num");
                let got = m.row(r)[c];
                assert!(
                    (got - want).abs() < 1e-5,
                    "candidate {key} [{r}][{c}]: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn uniform_grid_covers_rotations_better_than_the_paper_sampler() {
    let paper = coverage(&paper_candidates(), 3000, 1);
    let grid = coverage(&uniform_grid(4200), 3000, 1);
    println!("paper sampler: {paper:?}\nuniform grid (4200): {grid:?}");
    assert!(grid.max_deg < paper.max_deg && grid.median_deg < paper.median_deg);
    // A near-uniform grid of 4200 rotations leaves no rotation much further than ~13 degrees.
    assert!(grid.max_deg < 15.0, "{grid:?}");
}

#[test]
fn the_fast_configurations_grid_covers_as_documented() {
    use refpose::solve::config::Sampler;
    use refpose::solve::SearchConfig;
    let Sampler::Uniform { count } = SearchConfig::fast().sampler else {
        panic!("the fast configuration samples a uniform grid");
    };
    let c = coverage(&uniform_grid(count), 3000, 1);
    println!("uniform grid ({count}): {c:?}");
    // The figures that `SearchConfig::fast` quotes (median 9.8, max 17 degrees).
    assert!(c.median_deg < 10.0 && c.max_deg < 17.5, "{c:?}");
}
