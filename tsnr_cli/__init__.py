"""tsnr: observer-embedded distributed Lyapunov MPC for tethered space net robots."""

__version__ = "0.1.0"
