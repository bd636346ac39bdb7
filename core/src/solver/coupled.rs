//! Coupled integration of bridge modes and vehicle DOFs (paper Eq. 2, §3.5; docs/physics.md §6–7).
//!
//! Unknowns x = [q (modal coordinates, unit modal mass); v (vehicle DOFs from static equilibrium)].
//! Bridge and vehicle are coupled only through the tyre contacts (no loss of contact): contact c is a
//! spring k_c and dashpot c_c on the relative displacement δ_c = v_w(c) − φ_c(t)·q − r_c(t), with φ_c the
//! bridge's displacement shape at the moving contact point (vertical: h + e α, e the offset from the
//! girder axis; lateral: p) and r_c the road irregularity (vertical only). Each contact also carries its
//! static share of the vehicle's weight onto the deck.
//!
//! **Monolithic coupling (choice).** Newmark average acceleration (β = ¼, γ = ½, settings) is applied to
//! the whole system, and the effective system is solved exactly at every step. Its bridge block is
//! diagonal plus the rank-n_c contact update, so it is eliminated with the Woodbury identity: the vehicle
//! DOFs are solved from an n_v × n_v system that includes the bridge's flexibility at the contacts, then
//! the modes follow — O(n_c² n_m + n_v³) per step instead of a dense (n_m + n_v)³ factorisation, with no
//! iteration and no allocation in the time loop.
//!
//! The integration is split into a plan (`plan`: everything constant, factorised once), the
//! step ([`CoupledSystem::step`], the state transition) and observers ([`super::observe`]) that see every
//! state: the time histories and the time maxima of the accident ratios of Eq. 5
//! ([`super::accident`]). [`simulate`] is the loop that ties them together.

use super::crossing::{Crossing, Forcing};
use super::error::SolverError;
use super::observe::{AccidentMaxima, History, HistoryRecorder, JobResult, Observer};
use super::step::CoupledSystem;

/// Runs one crossing: plans it, steps it to the end and collects the accident-ratio maxima. `history`
/// receives the time histories when given.
pub fn simulate(
    c: &Crossing,
    forcing: &dyn Forcing,
    history: Option<&mut History>,
) -> Result<JobResult, SolverError> {
    let mut sys = CoupledSystem::new(c)?;
    let mut maxima = AccidentMaxima::new(&sys);
    let mut recorder = history.map(|h| HistoryRecorder::new(&sys, h));
    while let Some(view) = sys.step(forcing)? {
        maxima.observe(&view);
        if let Some(r) = recorder.as_mut() {
            r.observe(&view);
        }
    }
    Ok(maxima.result(sys.dimensions()))
}
