"""Reference for metrics::probe (dual ridge classifier on standardised features).

Run: python3 tools/probe_reference.py  (prints the scores the Rust test expects)."""
import numpy as np

X = np.array([[0, 0], [1, 0], [0, 2], [1, 3]], float)
y = np.array([0, 1, 1, 0])
ridge = 0.5
mu, sd = X.mean(0), X.std(0)
Z = (X - mu) / sd
p = Z.shape[1]
K = Z @ Z.T / p
lam = ridge * np.mean(np.diag(K))
Y = np.stack([np.where(y == c, 1.0, -1.0) for c in range(2)], 1)
A = np.linalg.solve(K + lam * np.eye(len(Z)), Y)
x = (np.array([0.5, 1.0]) - mu) / sd
print(repr(list((x @ Z.T / p) @ A)))
