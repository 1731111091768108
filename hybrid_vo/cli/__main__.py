"""`python -m hybrid_vo.cli ...` (also what `torchrun -m hybrid_vo.cli` runs)."""
from hybrid_vo.cli import main

if __name__ == "__main__":
    main()
