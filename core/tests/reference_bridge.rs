//! The FE beam model and its eigen-solver (`modal::fe`, `modal::eigen`): analytic beam frequencies, the
//! banded Lanczos solver against a dense generalized solve, mass-orthonormality, and the calibrated
//! reference (Orwell-like) bridge. Run with `cargo test --release -p wvbi-core --test reference_bridge`.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::PI;

use nalgebra::{DMatrix, SymmetricEigen};
use wvbi_core::modal::eigen::{self, SymBand, Want};
use wvbi_core::modal::fe::{self, BeamLine, DofGroup, SectionProps, StructureSpec};
use wvbi_core::modal::{ModalError, ModeKind};
use wvbi_core::Bridge;

type R = Result<(), Box<dyn std::error::Error>>;

fn reference_bridge() -> Result<Bridge, Box<dyn std::error::Error>> {
    // The bridge file alone (the campaign file now also needs its vehicle files).
    Ok(Bridge::parse(
        "examples/orwell.toml",
        include_str!("../../examples/orwell.toml"),
    )?)
}

/// A simply supported uniform beam (pinned ends for both bending planes, torsion fixed at the ends,
/// axial fixed at the west end).
fn simply_supported(length: f64, elements: usize, props: SectionProps) -> BeamLine {
    let mut line = BeamLine::uniform(length, elements, props);
    let last = line.n_nodes() - 1;
    for (node, axial) in [(0, true), (last, false)] {
        let f = &mut line.fixed[node];
        f[fe::V] = true;
        f[fe::W] = true;
        f[fe::RX] = true;
        f[fe::U] = axial;
    }
    line
}

/// (a) Vertical and lateral frequencies of a simply supported beam: (nπ/L)²√(EI/m)/(2π), first 5 modes
/// of each plane within 0.2 %.
#[test]
fn simply_supported_beam_matches_analytic_frequencies() -> R {
    let (l, m) = (60.0, 2.0e4);
    let props = SectionProps {
        ea: 2.5e11,
        ei_vertical: 6.0e11,
        ei_lateral: 2.0e12,
        gj: 5.0e11,
        mass: m,
        polar_mass: 3.0e5,
    };
    let line = simply_supported(l, 40, props);
    let cap = 1.05 * (5.0 * PI / l).powi(2) * (props.ei_lateral / m).sqrt() / (2.0 * PI);
    let modes = line.modes(cap)?;
    assert_eq!(modes.frequency_hz.len(), modes.sturm_count);
    for (group, ei) in [
        (DofGroup::Vertical, props.ei_vertical),
        (DofGroup::Lateral, props.ei_lateral),
    ] {
        let f: Vec<f64> = (0..modes.frequency_hz.len())
            .filter(|&n| modes.group[n] == group)
            .map(|n| modes.frequency_hz[n])
            .collect();
        assert!(f.len() >= 5, "{group:?}: only {} modes", f.len());
        for (n, fe_hz) in f.iter().take(5).enumerate() {
            let k = (n + 1) as f64 * PI / l;
            let exact = k * k * (ei / m).sqrt() / (2.0 * PI);
            let err = (fe_hz / exact - 1.0).abs();
            println!(
                "{group:?} mode {}: FE {fe_hz:.6} Hz, exact {exact:.6} Hz, error {err:.2e}",
                n + 1
            );
            assert!(err < 2e-3, "{group:?} mode {}: {fe_hz} vs {exact}", n + 1);
        }
    }
    // Torsion and axial modes of the same line, also analytic: fixed–fixed torsion f = n c/(2L),
    // fixed–free axial f = (2n − 1) c/(4L).
    let torsion: Vec<f64> = (0..modes.frequency_hz.len())
        .filter(|&n| modes.group[n] == DofGroup::Torsion)
        .map(|n| modes.frequency_hz[n])
        .collect();
    let ct = (props.gj / props.polar_mass).sqrt();
    assert!((torsion[0] / (ct / (2.0 * l)) - 1.0).abs() < 2e-3);
    let axial: Vec<f64> = (0..modes.frequency_hz.len())
        .filter(|&n| modes.group[n] == DofGroup::Longitudinal)
        .map(|n| modes.frequency_hz[n])
        .collect();
    let ca = (props.ea / m).sqrt();
    assert!((axial[0] / (ca / (4.0 * l)) - 1.0).abs() < 2e-3);
    Ok(())
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Dense generalized eigenvalues (ascending) and M-orthonormal vectors via a Cholesky factor of M.
fn dense_generalized(k: &DMatrix<f64>, m: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let l = nalgebra::Cholesky::new(m.clone()).expect("M SPD").l();
    let x = l.solve_lower_triangular(k).expect("solve");
    let c = l.solve_lower_triangular(&x.transpose()).expect("solve");
    let c = (&c + c.transpose()) * 0.5;
    let eig = SymmetricEigen::new(c);
    let z = l
        .transpose()
        .solve_upper_triangular(&eig.eigenvectors)
        .expect("solve");
    let mut order: Vec<usize> = (0..k.nrows()).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let vals = order.iter().map(|&i| eig.eigenvalues[i]).collect();
    let vecs = DMatrix::from_fn(k.nrows(), k.nrows(), |r, c| z[(r, order[c])]);
    (vals, vecs)
}

/// (b) The banded LDLᵀ solves a random band system and its negative pivots count the eigenvalues below
/// a shift (Sturm sequence), as a dense eigen-solve says.
#[test]
fn banded_ldlt_solves_and_counts_eigenvalues() -> R {
    let (n, kd) = (60, 3);
    let mut rng = Lcg(3);
    let mut k = SymBand::zeros(n, kd);
    let mut m = SymBand::zeros(n, kd);
    for i in 0..n {
        k.add(i, i, 7.0 + 4.0 * rng.next() + 0.2 * i as f64);
        m.add(i, i, 1.0 + rng.next());
        for j in i.saturating_sub(kd)..i {
            k.add(i, j, 2.0 * rng.next() - 1.0);
            m.add(i, j, 0.1 * (2.0 * rng.next() - 1.0));
        }
    }
    let f = eigen::Ldlt::factor(&k)?;
    let b: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
    let mut x = b.clone();
    f.solve(&mut x);
    let mut y = vec![0.0; n];
    k.mul_vec(&x, &mut y);
    let err = y
        .iter()
        .zip(&b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-12, "LDLᵀ solve residual {err}");
    let (vals, _) = dense_generalized(&k.to_dense(), &m.to_dense());
    for mu in [
        vals[0] * 0.5,
        0.5 * (vals[9] + vals[10]),
        0.5 * (vals[40] + vals[41]),
    ] {
        let below = vals.iter().filter(|&&v| v < mu).count();
        assert_eq!(eigen::sturm_count(&k, &m, mu)?, below, "shift {mu}");
    }
    Ok(())
}

/// (b) The banded shift-invert block Lanczos solver agrees with a dense nalgebra generalized solve on a
/// random banded SPD pencil, and finds multiple eigenvalues of multiplicity above its block size.
#[test]
fn eigen_solver_matches_dense_generalized_solve() -> R {
    let (n, kd) = (400, 4);
    let mut rng = Lcg(7);
    let mut k = SymBand::zeros(n, kd);
    let mut m = SymBand::zeros(n, kd);
    for i in 0..n {
        k.add(i, i, 9.0 + 4.0 * rng.next() + 0.05 * i as f64);
        m.add(i, i, 1.0 + rng.next());
        for j in i.saturating_sub(kd)..i {
            k.add(i, j, 2.0 * rng.next() - 1.0);
            m.add(i, j, 0.2 * (2.0 * rng.next() - 1.0));
        }
    }
    let (kdn, mdn) = (k.to_dense(), m.to_dense());
    let (vals, vecs) = dense_generalized(&kdn, &mdn);
    let cap = 0.5 * (vals[29] + vals[30]);
    let r = eigen::solve(&k, &m, Want::Below(cap), &eigen::Options::default())?;
    assert_eq!(r.values.len(), 30);
    assert_eq!(r.sturm_count, 30);
    assert!(r.max_residual < 1e-10, "residual {}", r.max_residual);
    for (i, (l, exact)) in r.values.iter().zip(&vals).enumerate() {
        assert!((l / exact - 1.0).abs() < 1e-10, "λ{i}: {l} vs {exact}");
        // Same vector up to sign: |φᵀ M φ_dense| = 1.
        let phi = nalgebra::DVector::from_column_slice(&r.vectors[i]);
        let c = (phi.transpose() * &mdn * vecs.column(i))[(0, 0)];
        assert!((c.abs() - 1.0).abs() < 1e-7, "mode {i}: overlap {c}");
    }
    println!(
        "random pencil: 30 eigenpairs, {} operator applications, {} restarts",
        r.operator_applications, r.restarts
    );
    // A small basis (40 vectors for 30 eigenpairs) forces restarts with locking; same answer.
    let small = eigen::Options {
        max_basis: 40,
        ..eigen::Options::default()
    };
    let rs = eigen::solve(&k, &m, Want::Below(cap), &small)?;
    assert_eq!(rs.values.len(), 30);
    assert!(rs.restarts >= 1);
    for (l, exact) in rs.values.iter().zip(&vals) {
        assert!((l / exact - 1.0).abs() < 1e-10, "{l} vs {exact}");
    }
    println!(
        "  with a 40-vector basis: {} restarts, {} operator applications",
        rs.restarts, rs.operator_applications
    );
    let low = eigen::solve(&k, &m, Want::Lowest(5), &eigen::Options::default())?;
    assert_eq!(low.values.len(), 5);
    for (l, exact) in low.values.iter().zip(&vals) {
        assert!((l / exact - 1.0).abs() < 1e-10, "{l} vs {exact}");
    }
    assert_eq!(low.sturm_count, 5);

    // Five identical uncoupled tridiagonal blocks, interleaved (band 5): every eigenvalue five-fold,
    // more than the block size of 3 (and 1 below); the Sturm count guarantees that every copy is
    // found, whether through rounding noise in the Krylov space or through locking restarts.
    let (nb, copies) = (60, 5);
    let n2 = nb * copies;
    let mut k2 = SymBand::zeros(n2, copies);
    let mut m2 = SymBand::zeros(n2, copies);
    for b in 0..copies {
        for i in 0..nb {
            let gi = i * copies + b;
            k2.add(gi, gi, 2.0);
            m2.add(gi, gi, 1.0);
            if i > 0 {
                k2.add(gi, gi - copies, -1.0);
            }
        }
    }
    let (vals2, _) = dense_generalized(&k2.to_dense(), &m2.to_dense());
    let cap2 = 0.5 * (vals2[3 * copies - 1] + vals2[3 * copies]);
    let r2 = eigen::solve(&k2, &m2, Want::Below(cap2), &eigen::Options::default())?;
    assert_eq!(r2.values.len(), 3 * copies);
    for (a, b) in r2.values.iter().zip(&vals2) {
        assert!((a / b - 1.0).abs() < 1e-10, "{a} vs {b}");
    }
    println!(
        "multiplicity test: {} eigenpairs, {} restarts",
        r2.values.len(),
        r2.restarts
    );
    // Single-vector Lanczos (block size 1) on the same pencil: the copies come from restarts.
    let opts1 = eigen::Options {
        block_size: 1,
        ..eigen::Options::default()
    };
    let r1 = eigen::solve(&k2, &m2, Want::Below(cap2), &opts1)?;
    assert_eq!(r1.values.len(), 3 * copies);
    for (a, b) in r1.values.iter().zip(&vals2) {
        assert!((a / b - 1.0).abs() < 1e-10, "{a} vs {b}");
    }
    println!("  with block size 1: {} restarts", r1.restarts);
    Ok(())
}

/// max |ΦᵀMΦ − I| with the assembled FE mass matrix.
fn orthonormality(line: &BeamLine, vectors: &[Vec<f64>]) -> Result<f64, ModalError> {
    let a = line.assemble()?;
    let free: Vec<Vec<f64>> = vectors
        .iter()
        .map(|v| a.dofs.iter().map(|&d| v[d]).collect())
        .collect();
    let mut worst: f64 = 0.0;
    let mut mv = vec![0.0; a.dofs.len()];
    for (i, fi) in free.iter().enumerate() {
        a.m.mul_vec(fi, &mut mv);
        for (j, fj) in free.iter().enumerate() {
            let d: f64 = fj.iter().zip(&mv).map(|(x, y)| x * y).sum();
            worst = worst.max((d - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    Ok(worst)
}

/// (c) Mass-orthonormality φᵀMφ = I within 1e-8, for the beam and for the reference bridge line.
#[test]
fn modes_are_mass_orthonormal() -> R {
    let props = SectionProps {
        ea: 2.5e11,
        ei_vertical: 6.0e11,
        ei_lateral: 2.0e12,
        gj: 5.0e11,
        mass: 2.0e4,
        polar_mass: 3.0e5,
    };
    let beam = simply_supported(60.0, 40, props);
    let bm = beam.modes(30.0)?;
    let e = orthonormality(&beam, &bm.vectors)?;
    assert!(e < 1e-8, "beam: {e}");
    let bridge = reference_bridge()?;
    let spec = StructureSpec::default();
    let (line, _) = fe::calibrated_line(&bridge, &spec, 0)?;
    let lm = line.modes(spec.max_frequency_hz)?;
    let e = orthonormality(&line, &lm.vectors)?;
    println!(
        "reference line: {} modes ≤ 5 Hz, max |ΦᵀMΦ − I| = {e:.2e}",
        lm.vectors.len()
    );
    assert!(e < 1e-8, "bridge: {e}");
    assert!(lm.orthonormality_error < 1e-8);
    Ok(())
}

/// (d) The calibrated reference bridge: first lateral 0.5 Hz and first vertical 0.77 Hz (within 0.5 %),
/// every mode ≤ 5 Hz found (= Sturm count), the first lateral mode's largest displacement in P8–P11.
#[test]
fn reference_bridge_modes() -> R {
    let bridge = reference_bridge()?;
    let spec = StructureSpec::default();
    let t0 = std::time::Instant::now();
    let (model, report) = fe::reference_modes(&bridge, &spec)?;
    let elapsed = t0.elapsed();
    model.validate()?;
    assert_eq!(model.girders.len(), 2);
    for g in &report.girders {
        println!(
            "girder {}: {} nodes, {} elements, {} DOF ({} free, half-bandwidth {}), scales EI_y × {:.4}, EI_z × {:.4} \
             (uncalibrated {:.4} Hz vertical, {:.4} Hz lateral, {} Newton steps); Sturm count ≤ 5 Hz {}, found {}, \
             longitudinal dropped {}; first lateral {:?}, vertical {:?}, torsion {:?}, longitudinal {:?} Hz; \
             deck mass {:.0} t; residual {:.1e}, orthonormality {:.1e}",
            g.girder,
            g.nodes,
            g.elements,
            g.dofs,
            g.free_dofs,
            g.half_bandwidth,
            g.calibration.vertical_scale,
            g.calibration.lateral_scale,
            g.calibration.uncalibrated_first_vertical_hz,
            g.calibration.uncalibrated_first_lateral_hz,
            g.calibration.lateral_iterations,
            g.sturm_count,
            g.modes_found,
            g.longitudinal_dropped,
            g.first_lateral_hz,
            g.first_vertical_hz,
            g.first_torsion_hz,
            g.first_longitudinal_hz,
            g.deck_mass_kg / 1e3,
            g.max_residual,
            g.orthonormality_error,
        );
        assert_eq!(g.modes_found, g.sturm_count);
        assert!(g.max_residual < 1e-6, "residual {}", g.max_residual);
    }
    println!(
        "{} modes ≤ 5 Hz in the modal model (both girders), built in {:.3} s",
        model.n_modes(),
        elapsed.as_secs_f64()
    );
    for (n, m) in report.modes.iter().enumerate().step_by(2).take(40) {
        println!(
            "  mode {:>3}: {:>7.4} Hz {:?} girder {} {} participation {:.3?}",
            n + 1,
            m.frequency_hz,
            m.kind,
            model.girders[m.girder].name,
            m.dominant_span,
            m.participation
        );
    }
    let count = |k: ModeKind| report.modes.iter().filter(|m| m.kind == k).count();
    println!(
        "kinds: {} lateral, {} vertical, {} torsional; highest kept {:.4} Hz",
        count(ModeKind::Lateral),
        count(ModeKind::Vertical),
        count(ModeKind::Torsion),
        model.modes.last().map_or(0.0, |m| m.frequency_hz)
    );
    // Counts: kept + longitudinal = Sturm count, per girder.
    let kept_per_girder = report.modes.iter().filter(|m| m.girder == 0).count();
    let g0 = &report.girders[0];
    assert_eq!(
        kept_per_girder + g0.longitudinal_dropped + g0.participation_dropped,
        g0.sturm_count
    );
    assert_eq!(model.n_modes(), 2 * kept_per_girder);
    assert!(model
        .modes
        .windows(2)
        .all(|w| w[0].frequency_hz <= w[1].frequency_hz));
    assert!(model
        .modes
        .iter()
        .all(|m| m.frequency_hz <= 5.0 && m.damping == 0.01));

    // Targets, recomputed by the full solve of the calibrated model.
    let first = |k: ModeKind| {
        report
            .modes
            .iter()
            .position(|m| m.kind == k)
            .ok_or(format!("no {k:?} mode"))
    };
    let il = first(ModeKind::Lateral)?;
    let iv = first(ModeKind::Vertical)?;
    let (fl, fv) = (report.modes[il].frequency_hz, report.modes[iv].frequency_hz);
    assert!((fl / 0.5 - 1.0).abs() < 5e-3, "first lateral {fl} Hz");
    assert!((fv / 0.77 - 1.0).abs() < 5e-3, "first vertical {fv} Hz");
    assert_eq!(model.kind(il), ModeKind::Lateral);
    assert_eq!(model.kind(iv), ModeKind::Vertical);

    // The first lateral mode lives in P8–P11 (its largest |p|).
    let g = report.modes[il].girder;
    let nn = model.girders[g].x.len();
    let p = |j: usize| model.shapes[g][(il * nn + j) * 3].abs();
    let jmax = (0..nn).max_by(|&a, &b| p(a).total_cmp(&p(b))).unwrap_or(0);
    let xmax = model.girders[g].x[jmax];
    println!("first lateral mode: max |p| at x = {xmax:.1} m");
    let at_pier = |i: usize| {
        let j = (0..nn)
            .min_by(|&a, &b| {
                (model.girders[g].x[a] - bridge.pier_x[i])
                    .abs()
                    .total_cmp(&(model.girders[g].x[b] - bridge.pier_x[i]).abs())
            })
            .unwrap_or(0);
        p(j) / p(jmax)
    };
    println!(
        "  |p| at P8, P9, P10, P11 relative to the maximum: {:.3} {:.3} {:.3} {:.3}",
        at_pier(7),
        at_pier(8),
        at_pier(9),
        at_pier(10)
    );
    assert!(
        xmax > bridge.pier_x[7] && xmax < bridge.pier_x[10],
        "x = {xmax}"
    );
    // The same mode is zero on the other girder.
    let other = 1 - g;
    assert!(model.shapes[other][il * nn * 3..(il + 1) * nn * 3]
        .iter()
        .all(|&v| v == 0.0));
    Ok(())
}

/// A `[structure]` section parses with defaults for missing keys and rejects unknown ones.
#[test]
fn structure_spec_toml() -> R {
    let s: StructureSpec =
        toml::from_str("element_length_m = 4.0\n[calibration]\nfirst_lateral_hz = 0.6\n")?;
    assert_eq!(s.element_length_m, 4.0);
    assert_eq!(s.calibration.first_lateral_hz, 0.6);
    assert_eq!(s.calibration.first_vertical_hz, 0.77);
    assert_eq!(s.section, fe::BoxSectionSpec::default());
    assert!(toml::from_str::<StructureSpec>("elemnt_length_m = 4.0").is_err());
    let bridge = reference_bridge()?;
    let mut bad = StructureSpec::default();
    bad.haunch.piers = vec!["P20".into()];
    let e = bad.validate(&bridge).expect_err("unknown pier").to_string();
    assert!(
        e.starts_with("structure.haunch.piers:") && e.contains("P20") && e.contains("P19"),
        "{e}"
    );
    Ok(())
}
