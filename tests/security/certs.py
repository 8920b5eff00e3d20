"""Test-time certificates made with the ``openssl`` command line (no private key is ever committed): a CA and
certificates signed by it, each with one common name, SANs ``localhost`` / ``127.0.0.1`` and both serverAuth and
clientAuth (a node uses one certificate to listen and to connect), EC P-256 keys in PKCS#8 PEM."""

from __future__ import annotations

import subprocess
from pathlib import Path

EXT = "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\nbasicConstraints=CA:FALSE\n"


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


class CertificateAuthority:
    """``CertificateAuthority(folder, "test-ca").issue("teleop")`` -> (cert path, key path)."""

    def __init__(self, folder: Path, name: str):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.cert, self.key = self.folder / f"{name}.pem", self.folder / f"{name}.key"
        _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-days", "1",
                 "-keyout", str(self.key), "-out", str(self.cert), "-subj", f"/CN={name}")

    def issue(self, common_name: str) -> tuple[Path, Path]:
        cert, key = self.folder / f"{common_name}.pem", self.folder / f"{common_name}.key"
        csr, ext = self.folder / f"{common_name}.csr", self.folder / f"{common_name}.ext"
        ext.write_text(EXT)
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-keyout", str(key),
                 "-out", str(csr), "-subj", f"/CN={common_name}")
        _openssl("x509", "-req", "-in", str(csr), "-CA", str(self.cert), "-CAkey", str(self.key),
                 "-CAcreateserial", "-days", "1", "-out", str(cert), "-extfile", str(ext))
        return cert, key

    def env(self, common_name: str | None) -> dict[str, str]:
        """``EW2D_ZENOH_TLS_*`` of a node with a certificate for ``common_name`` (None: trusts the CA, no
        certificate of its own)."""
        env = {"EW2D_ZENOH_TLS_ROOT_CA": str(self.cert)}
        if common_name is not None:
            cert, key = self.issue(common_name)
            env.update(EW2D_ZENOH_TLS_CERTIFICATE=str(cert), EW2D_ZENOH_TLS_PRIVATE_KEY=str(key),
                       EW2D_ZENOH_TLS_MTLS="true")
        return env
