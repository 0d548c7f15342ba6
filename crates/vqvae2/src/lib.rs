//! vqvae2
