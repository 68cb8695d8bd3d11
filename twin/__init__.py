"""The twin: scenario, physics (the one energy model), evaluator, vehicle emulator, clock."""
