"""Our runtime through its C ABI (include/mmvae.h), loaded with ctypes from libmmvae.so."""

import ctypes as C

import numpy as np

OK = 0
# MMVAE_ABI_VERSION of the header these declarations follow; the library must report the same.
ABI_VERSION = 3


class ModelInfo(C.Structure):
    """`struct mmvae_model_info` of ABI 2."""
    _fields_ = [(n, C.c_size_t) for n in
                ("image_size", "image_channels", "max_steps", "step_dim", "max_tokens",
                 "vocab_size", "latent_dim")]


def _ptr(arr):
    """The address of a contiguous numpy array (an int: 2 µs a call, where numpy's
    `.ctypes.data_as(POINTER(...))` takes 3.6), or NULL for None. The caller converts the
    array to the element type the C parameter takes."""
    return None if arr is None else arr.ctypes.data


class Library:
    """The exported functions with their C signatures."""

    def __init__(self, path):
        lib = C.CDLL(str(path))
        u32, size, vp = C.c_uint32, C.c_size_t, C.c_void_p
        # arrays go in as addresses (`_ptr`): `float *`, `uint8_t *`, `uint32_t *` of the header
        f32p = u8p = u32p = vp
        sig = {
            "mmvae_model_load_file": [C.c_char_p, C.POINTER(vp)],
            "mmvae_model_free": [vp],
            "mmvae_model_info_get": [vp, C.POINTER(ModelInfo)],
            "mmvae_session_new": [vp, C.POINTER(vp)],
            "mmvae_session_free": [vp],
            "mmvae_session_generate": [vp, u8p, size, u32p, size, vp, f32p, size, C.POINTER(size)],
            "mmvae_session_caption": [vp, f32p, size, u8p, size, u32p, size, C.POINTER(size)],
            "mmvae_session_encode": [vp, u8p, size, f32p, size, u32p, size, f32p, f32p, size],
            "mmvae_last_error_message": [C.c_char_p, size, C.POINTER(size)],
        }
        for name, args in sig.items():
            fn = getattr(lib, name)
            fn.argtypes = args
            fn.restype = None if name.endswith("_free") else u32
        lib.mmvae_abi_version.argtypes = []
        lib.mmvae_abi_version.restype = u32
        if lib.mmvae_abi_version() != ABI_VERSION:
            raise RuntimeError(f"{path} implements ABI {lib.mmvae_abi_version()}; "
                               f"these declarations follow ABI {ABI_VERSION}")
        self.lib = lib

    def check(self, code, what):
        if code != OK:
            buf = C.create_string_buffer(1024)
            self.lib.mmvae_last_error_message(buf, len(buf), None)
            raise RuntimeError(f"{what} failed with code {code}: {buf.value.decode()}")


class Session:
    """One model and one session; every call returns numpy arrays."""

    def __init__(self, lib, model_path):
        self.lib, self.api = lib, lib.lib
        self.model, self.session = C.c_void_p(), C.c_void_p()
        lib.check(self.api.mmvae_model_load_file(str(model_path).encode(), C.byref(self.model)),
                  f"loading {model_path}")
        self.info = ModelInfo()
        lib.check(self.api.mmvae_model_info_get(self.model, C.byref(self.info)), "info")
        lib.check(self.api.mmvae_session_new(self.model, C.byref(self.session)), "session_new")

    def close(self):
        self.api.mmvae_session_free(self.session)
        self.api.mmvae_model_free(self.model)

    @staticmethod
    def _as(arr, dtype):
        """`arr` contiguous in the element type of its C parameter, or None."""
        return None if arr is None else np.ascontiguousarray(arr, dtype)

    def generate(self, image, tokens):
        """trajectory (max_steps, step_dim) of an image (S, S, 3) u8 and token ids (or None)."""
        i = self.info
        out = np.zeros(i.max_steps * i.step_dim, np.float32)
        steps, tok, image = C.c_size_t(), self._as(tokens, np.uint32), self._as(image, np.uint8)
        self.lib.check(self.api.mmvae_session_generate(
            self.session, _ptr(image), 0 if image is None else image.size,
            _ptr(tok), 0 if tok is None else tok.size, None,
            _ptr(out), out.size, C.byref(steps)), "generate")
        return out.reshape(i.max_steps, i.step_dim)[: steps.value]

    def caption(self, trajectory, image):
        """Word ids (up to the end token) of a trajectory (steps, step_dim) and an image (or None)."""
        traj, image = np.ascontiguousarray(trajectory, np.float32), self._as(image, np.uint8)
        out = np.zeros(self.info.max_tokens, np.uint32)
        n = C.c_size_t()
        self.lib.check(self.api.mmvae_session_caption(
            self.session, _ptr(traj), traj.shape[0], _ptr(image),
            0 if image is None else image.size, _ptr(out), out.size, C.byref(n)),
            "caption")
        return out[: n.value].astype(np.int64)

    def encode(self, image=None, trajectory=None, tokens=None):
        """(mean, var) (latent_dim,) of the joint posterior of the given modalities."""
        z = self.info.latent_dim
        mu, var = np.zeros(z, np.float32), np.zeros(z, np.float32)
        traj = self._as(trajectory, np.float32)
        tok, image = self._as(tokens, np.uint32), self._as(image, np.uint8)
        self.lib.check(self.api.mmvae_session_encode(
            self.session, _ptr(image), 0 if image is None else image.size,
            _ptr(traj), 0 if traj is None else traj.shape[0],
            _ptr(tok), 0 if tok is None else tok.size,
            _ptr(mu), _ptr(var), z), "encode")
        return mu, var
