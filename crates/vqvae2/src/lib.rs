//! The conditional hierarchical VQ-VAE (stage 1 and stage 2). Not built yet: see issues 4 and 8.
