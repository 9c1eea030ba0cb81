"""Neural abstraction: ReLU model, cells, planning and robust transition control."""
