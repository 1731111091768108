"""`python -m hybrid_vo ...`: the hybrid-vo command line."""
from hybrid_vo.cli import main

if __name__ == "__main__":
    main()
