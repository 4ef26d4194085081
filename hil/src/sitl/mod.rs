//! Real PX4 SITL processes flying the world ([`slung_host_sim::sitl`]): where the runtime comes
//! from ([`runtime`]) and the processes themselves ([`instances`]).

pub mod instances;
pub mod runtime;

pub use instances::Px4Instance;
pub use runtime::Px4Runtime;
