//! The memory neuron network.
