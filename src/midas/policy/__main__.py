"""`python -m midas.policy`: print every preset's parameter count (without the prompt LM)."""

from midas.policy.config import main

main()
