//! From clouds to maps: returns placed in a map frame ([`scan`]), the static map of a
//! window ([`static_map`]), the ground plane under it ([`ground`]), maps along a drive from
//! past scans only ([`online_map`]) and the MCAP log of their costs ([`cost_log`]).

pub mod cost_log;
pub mod ground;
pub mod online_map;
pub mod scan;
pub mod static_map;
