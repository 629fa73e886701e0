"""What the lifters share: the names of their 3D output and its container (numpy or pandas)."""

from __future__ import annotations

import pandas as pd
from sklearn.utils.validation import check_is_fitted

from sklift.utils import COORDS_3D, make_feature_names

__all__ = ["PoseOutputMixin"]


class PoseOutputMixin:
    """``get_feature_names_out`` and ``set_output`` of an estimator that predicts 3D poses."""

    def _as_output(self, X, poses):
        """``poses`` (n, K * 3) as set by :meth:`set_output`, with ``X``'s index for pandas."""
        if getattr(self, "_sklearn_output_config", {}).get("transform") == "pandas":
            index = X.index if isinstance(X, pd.DataFrame) else None
            return pd.DataFrame(poses, index=index, columns=self.get_feature_names_out())
        return poses

    def get_feature_names_out(self, input_features=None):
        """Names of the 3D pose columns of :meth:`predict`.

        Parameters
        ----------
        input_features : array-like of str, default=None
            Ignored: the output names come from the fitted keypoints.

        Returns
        -------
        names : ndarray of str of shape (n_keypoints * 3,)
            ``nose_x, nose_y, nose_z, ...``.
        """
        check_is_fitted(self, "keypoints_")
        return make_feature_names(self.keypoints_, COORDS_3D)

    def set_output(self, *, transform=None):
        """Choose the container of :meth:`predict`: ``"pandas"`` for a DataFrame.

        Parameters
        ----------
        transform : {"default", "pandas"}, default=None
            ``"pandas"``: :meth:`predict` returns a DataFrame with the 3D feature names and the
            input's index; ``"default"``: a numpy array; None: unchanged.

        Returns
        -------
        self : estimator
            The estimator.
        """
        if transform is None:
            return self
        if transform not in ("default", "pandas"):
            raise ValueError(f"transform must be 'default' or 'pandas', got {transform!r}.")
        self._sklearn_output_config = {"transform": transform}
        return self
