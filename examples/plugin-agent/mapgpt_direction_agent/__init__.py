"""An example mapgpt agent: each step the model picks the lettered direction that fits the instruction next."""
