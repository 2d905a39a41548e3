//! The evaluation of cost maps against held-out demonstrations: the paper's figures and
//! the ground-truth ones as one typed report ([`report`]), the reference cost maps a
//! learned one must beat, fitted by a proper search ([`reference`], on the minimisers of
//! [`search`]), how dear the demonstrations say an obstacle is ([`obstacle_price`]), and
//! the reproduction of the paper's Tables I–IV from such reports ([`reproduction`]).

pub mod obstacle_price;
pub mod reference;
pub mod report;
pub mod reproduction;
pub mod search;

#[cfg(test)]
mod tests;

pub use reference::{
    best_constant_cost, handcrafted_costs, oracle, relative_hidden_cost, ConstantReference,
    HandcraftedReference, HeldOut, OracleReference, ReferenceError, SearchOptions,
};
pub use report::{
    evaluate, CostMapScores, Evaluation, EvaluationData, EvaluationError, EvaluationOptions,
    EvaluationReport, FittedReferences, Learned, Picture, PictureMap, Progress, TruthView,
};
