//! `wvbi bridge build|info` and loading a bridge's modal model from any supported source.

use std::path::Path;

use anyhow::{bail, Context, Result};
use wvbi_core::modal::{beam::BeamFile, mdyn, native, ModalModel};

use super::npy::write_atomic;

/// Reads a modal model from a modal folder (MDyn/ABAQUS text files), a native `.json` file, or a bridge
/// TOML (a `[simply_supported]` beam).
pub fn load_modal(path: &Path) -> Result<ModalModel> {
    if path.is_dir() {
        let read = |name: &str| -> Result<String> {
            let p = path.join(name);
            std::fs::read_to_string(&p).with_context(|| format!("{}: cannot read", p.display()))
        };
        let (nodes, modal, freqs, beams, vb) = (
            read("NodeInformation.txt")?,
            read("ModalInformation.txt")?,
            read("FrequencyInformation.txt")?,
            read("BeamInformation.txt")?,
            read("VehicleBeams.txt")?,
        );
        let texts = mdyn::MdynTexts {
            nodes: &nodes,
            modal: &modal,
            frequencies: &freqs,
            beams: &beams,
            vehicle_beams: &vb,
        };
        let name = path
            .file_name()
            .map_or("modal folder".into(), |n| n.to_string_lossy().to_string());
        return mdyn::parse(&texts, &name).map_err(|e| anyhow::anyhow!("{}/{e}", path.display()));
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let file = path.display().to_string();
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") => native::from_json(&file, &text).map_err(anyhow::Error::msg),
        Some("toml") => {
            let value: toml::Value =
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
            if value.get("simply_supported").is_some() {
                Ok(BeamFile::parse(&file, &text)?)
            } else {
                // A bridge geometry file: the project's FE model of its deck ([structure], or the
                // reference bridge's defaults).
                let bridge = wvbi_core::Bridge::parse(&file, &text)?;
                let spec = bridge.spec.structure.clone().unwrap_or_default();
                let (m, report) = wvbi_core::modal::fe::reference_modes(&bridge, &spec)
                    .map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
                for g in &report.girders {
                    tracing::info!(?g, "FE girder");
                }
                Ok(m)
            }
        }
        _ => bail!("{file}: not a modal folder, a native .json modal file or a bridge .toml"),
    }
}

/// `wvbi bridge build FILE --out MODES.json`.
pub fn build(file: &Path, out: &Path) -> Result<()> {
    let m = load_modal(file)?;
    let json = native::to_json(&m);
    write_atomic(out, |w| std::io::Write::write_all(w, json.as_bytes()))?;
    outln!(
        "wrote {} ({} modes, {} girders)",
        out.display(),
        m.n_modes(),
        m.girders.len()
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
        "{}: {} modes, {} girder(s)",
        m.name,
        m.n_modes(),
        m.girders.len()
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
fn peak(m: &ModalModel, n: usize) -> (usize, f64) {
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
