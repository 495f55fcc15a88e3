//! (scaffold) simulator
