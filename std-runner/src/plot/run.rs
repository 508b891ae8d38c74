//! confluent plot RUN_DIR.
