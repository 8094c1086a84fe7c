//! Writers of the files the service returns: glTF 2.0 binary models.

pub mod glb;
