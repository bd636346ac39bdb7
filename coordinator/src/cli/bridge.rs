//! `wvbi bridge build|info` and loading a bridge's modal model from any supported source.

use std::path::Path;

use anyhow::Result;
use wvbi_core::modal::{native, ModalModel};

use super::npy::write_atomic;

/// Reads a modal model from any supported source (see [`wvbi_core::modal::load`]).
pub fn load_modal(path: &Path) -> Result<ModalModel> {
    Ok(wvbi_core::modal::load(path)?)
}

/// `wvbi bridge build FILE --out MODES.json`.
pub fn build(file: &Path, out: &Path) -> Result<()> {
    let m = load_modal(file)?;
    let json = native::to_json(&m);
    write_atomic(out, |w| std::io::Write::write_all(w, json.as_bytes()))?;
    outln!(
        "wrote {} ({}, {})",
        out.display(),
        super::progress::count(m.n_modes() as u64, "mode", "modes"),
        super::progress::count(m.girders.len() as u64, "girder", "girders")
    );
    Ok(())
}

/// `wvbi bridge info MODES`: one line per mode. A closed pipe (`| head`) ends the listing quietly.
pub fn info(path: &Path) -> Result<()> {
    match write_info(path) {
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            Ok(())
        }
        other => other,
    }
}

fn write_info(path: &Path) -> Result<()> {
    use std::io::Write;
    let m = load_modal(path)?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{}: {}, {}",
        m.name,
        super::progress::count(m.n_modes() as u64, "mode", "modes"),
        super::progress::count(m.girders.len() as u64, "girder", "girders")
    )?;
    for g in &m.girders {
        writeln!(
            out,
            "  girder {} at y = {} m: {} nodes, x from {} to {} m",
            g.name,
            g.y,
            g.x.len(),
            g.x[0],
            g.x[g.x.len() - 1]
        )?;
    }
    writeln!(
        out,
        "{:>5} {:>10} {:>8} {:>9} {:>8} {:>10}  span",
        "mode", "f [Hz]", "ξ [%]", "kind", "girder", "peak x [m]"
    )?;
    for n in 0..m.n_modes() {
        let (g, x) = peak(&m, n);
        writeln!(
            out,
            "{:>5} {:>10.4} {:>8.2} {:>9} {:>8} {:>10.1}  {}",
            n + 1,
            m.modes[n].frequency_hz,
            m.modes[n].damping * 100.0,
            format!("{:?}", m.kind(n)).to_lowercase(),
            m.girders[g].name,
            x,
            m.span_name(x).unwrap_or_else(|| "-".into())
        )?;
    }
    Ok(())
}

/// The girder and x where mode n's dominant component peaks.
pub(crate) fn peak(m: &ModalModel, n: usize) -> (usize, f64) {
    let comp = match m.kind(n) {
        wvbi_core::modal::ModeKind::Lateral => 0,
        wvbi_core::modal::ModeKind::Vertical => 1,
        wvbi_core::modal::ModeKind::Torsion => 2,
    };
    let mut best = (0, 0.0, 0.0f64);
    for (g, gi) in m.girders.iter().enumerate() {
        let nn = gi.x.len();
        for j in 0..nn {
            let v = m.shapes[g][(n * nn + j) * 3 + comp].abs();
            if v > best.2 {
                best = (g, gi.x[j], v);
            }
        }
    }
    (best.0, best.1)
}
