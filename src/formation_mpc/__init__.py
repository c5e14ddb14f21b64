"""formation-mpc: decentralized MPC of robot teams carrying one payload in formation."""

__version__ = "0.1.0"
