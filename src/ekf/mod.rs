//! Estimators. PLACEHOLDER.
