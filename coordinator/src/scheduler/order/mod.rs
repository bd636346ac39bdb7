//! Lease orders: which ready jobs a worker is leased, and in what order. An order only chooses among
//! ready jobs, so it changes when results arrive, never what they are. The campaign file's
//! `policy.lease_order` names one ([`LeaseOrder`]); each order is one file here implementing
//! [`PickOrder`]. A new order is such a file, a variant of [`LeaseOrder`] (core/src/config/matrix.rs)
//! and its arm in [`pick_order`].

mod records_first;

use std::collections::HashSet;

pub use records_first::RecordsFirst;

use super::ready::{ReadyIndex, ReadyJob};
use super::LeaseOrder;

/// What an order sees of the scheduler.
pub struct LeaseView<'a> {
    /// The ready jobs, in (record, scenario, speed) order.
    pub ready: &'a ReadyIndex,
    /// Wind-record group of each scenario: scenarios with the same group share wind records.
    pub wind_group: &'a [u32],
}

/// A lease order.
pub trait PickOrder {
    /// Up to `max` distinct ready jobs to lease to a worker that holds the wind records `held` (group,
    /// record), in the order they are leased.
    fn pick(&self, view: &LeaseView<'_>, held: &HashSet<(u32, u64)>, max: usize) -> Vec<ReadyJob>;
}

/// The implementation of a campaign's lease order.
pub fn pick_order(order: LeaseOrder) -> &'static dyn PickOrder {
    match order {
        LeaseOrder::RecordsFirst => &RecordsFirst,
    }
}
