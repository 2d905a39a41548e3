//! The evaluation of cost maps against the held-out demonstrations: the reference cost
//! maps a learned one must beat, fitted by a proper search ([`reference`], on the
//! minimisers of [`search`]).

pub mod reference;
pub mod search;

#[cfg(test)]
mod tests;

pub use reference::{
    best_constant_cost, handcrafted_costs, oracle, relative_hidden_cost, ConstantReference,
    HandcraftedReference, HeldOut, OracleReference, ReferenceError, SearchOptions,
};
