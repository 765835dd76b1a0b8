"""A lightweight SITL-style autopilot that flies model (3) of the paper and senses the valley."""
