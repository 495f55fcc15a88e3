//! (scaffold) worker loop
