//! (scaffold) learner
