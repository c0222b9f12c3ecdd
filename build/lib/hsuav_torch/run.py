"""``python -m hsuav_torch.run``: the Hydra experiment app (see conf/ and the README)."""

from .experiment.app import main

if __name__ == "__main__":
    main()
