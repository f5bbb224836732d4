"""Process plumbing below every layer (no pydrake): signals, atomic outputs."""
