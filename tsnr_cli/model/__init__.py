"""Domain models: Hill dynamics and references, disturbances, the observer, communication, the theory checks."""
