//! The player's side of distributed robust Nash equilibrium seeking (Ye, "Distributed Robust
//! Seeking of Nash Equilibrium for Networked Games: An Extended State Observer based Approach").
//!
//! This library is the pure core a player needs, with no middleware in it: the formula language
//! ([`expr`]) and its compilation for the loop ([`program`]), scenario files ([`scenario`]), the communication graph ([`graph`]), costs and the
//! equilibrium ([`game`]), the stage-by-stage integrator ([`integrator`]) and the player itself
//! ([`player`]: consensus, PI and RISE observers, control law), and the player's side of the
//! distributed protocol as one family of state machines without I/O or clock, lockstep and real
//! time ([`proto`]), and a robot as the plant ([`robot`]: its poses in, its velocity commands out). The `nash_agent` binary wraps them in ROS 2 nodes.

pub mod expr;
pub mod game;
pub mod graph;
pub mod integrator;
pub mod player;
pub mod program;
pub mod proto;
pub mod robot;
pub mod scenario;

pub use game::{Cost, Game, NashEquilibrium};
pub use graph::Graph;
pub use integrator::Stepper;
pub use player::{Consensus, ControlInput, Estimates, PiObserver, Player, RiseObserver};
pub use scenario::{PlayerSpec, Scenario, ScenarioError};
