"""The kinematic grid plant and the rotary-wing energy model."""
