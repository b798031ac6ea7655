"""A small loopback Hub: the part of the Hugging Face Hub HTTP API that huggingface_hub and LeRobot use for
datasets, kept in memory, so that publishing and loading can be tested for real without a network.

Speaks: repo create, YAML validation, repo/revision info, refs, tree, paths-info, preupload (every file
"regular", so no LFS or Xet), ndjson commits, branch and tag create/delete, and ``resolve`` downloads with the
headers huggingface_hub's cache needs (``ETag``, ``X-Repo-Commit``, ``Content-Length``). Errors carry the
Hub's ``X-Error-Code`` headers, so huggingface_hub raises its own exception types. Writes need a known token;
a private repo answers like the Hub (401/404 ``RepoNotFound``) without its owner's token. Binds 127.0.0.1
only.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import re
import socket
import threading
import uuid
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

import yaml


def git_blob_oid(data: bytes) -> str:
    """The id git (and the Hub) gives a regular file: sha1 of ``blob <size>\\0<content>``."""
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@dataclass
class Repo:
    repo_id: str
    private: bool
    commits: dict[str, dict[str, bytes]] = field(default_factory=dict)  # sha -> {path: content}
    branches: dict[str, str] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)
    messages: dict[str, str] = field(default_factory=dict)  # sha -> commit summary

    def resolve(self, rev: str) -> str | None:
        if rev in self.branches:
            return self.branches[rev]
        if rev in self.tags:
            return self.tags[rev]
        return rev if rev in self.commits else None

    def commit(self, files: dict[str, bytes], summary: str) -> str:
        sha = hashlib.sha1(uuid.uuid4().bytes).hexdigest()
        self.commits[sha] = files
        self.messages[sha] = summary
        return sha


class HubError(Exception):
    def __init__(self, status: int, message: str, code: str | None = None, commit: str | None = None,
                 **body):
        super().__init__(message)
        self.status, self.message, self.code, self.commit, self.body = status, message, code, commit, body


_REPO = r"(?P<repo>[\w.\-]+/[\w.\-]+)"
_ROUTES: list[tuple[str, re.Pattern, str]] = [
    ("POST", re.compile(r"^/api/repos/create$"), "create_repo"),
    ("POST", re.compile(r"^/api/validate-yaml$"), "validate_yaml"),
    ("GET", re.compile(r"^/api/whoami-v2$"), "whoami"),
    ("GET", re.compile(rf"^/api/datasets/{_REPO}(?:/revision/(?P<rev>[^/]+))?$"), "repo_info"),
    ("GET", re.compile(rf"^/api/datasets/{_REPO}/refs$"), "refs"),
    ("GET", re.compile(rf"^/api/datasets/{_REPO}/tree/(?P<rev>[^/]+)(?P<path>/.*)?$"), "tree"),
    ("POST", re.compile(rf"^/api/datasets/{_REPO}/paths-info/(?P<rev>[^/]+)$"), "paths_info"),
    ("POST", re.compile(rf"^/api/datasets/{_REPO}/preupload/(?P<rev>[^/]+)$"), "preupload"),
    ("POST", re.compile(rf"^/api/datasets/{_REPO}/commit/(?P<rev>[^/]+)$"), "commit"),
    ("POST", re.compile(rf"^/api/datasets/{_REPO}/branch/(?P<name>[^/]+)$"), "create_branch"),
    ("DELETE", re.compile(rf"^/api/datasets/{_REPO}/branch/(?P<name>[^/]+)$"), "delete_branch"),
    ("POST", re.compile(rf"^/api/datasets/{_REPO}/tag/(?P<rev>[^/]+)$"), "create_tag"),
    ("DELETE", re.compile(rf"^/api/datasets/{_REPO}/tag/(?P<name>[^/]+)$"), "delete_tag"),
    ("GET", re.compile(rf"^/datasets/{_REPO}/resolve/(?P<rev>[^/]+)/(?P<path>.+)$"), "resolve"),
    ("HEAD", re.compile(rf"^/datasets/{_REPO}/resolve/(?P<rev>[^/]+)/(?P<path>.+)$"), "resolve"),
]


class HubServer:
    """``with HubServer(tokens={"hf_alice": "alice"}) as hub: hub.url`` -> ``http://127.0.0.1:<port>``."""

    def __init__(self, tokens: dict[str, str] | None = None):
        self.tokens = dict(tokens or {})
        self.repos: dict[str, Repo] = {}
        self.requests: list[tuple[str, str]] = []  # (method, path), for assertions
        self._lock = threading.Lock()
        self._conns: set[socket.socket] = set()  # open keep-alive connections, cut by stop()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self.url = ""

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> HubServer:
        hub = self

        class Handler(_Handler):
            server_hub = hub

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self._httpd.server_address[1]}"
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="hub-test-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving: open connections are cut and new ones refused (the network is down)."""
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        for conn in list(self._conns):
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)

    def __enter__(self) -> HubServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ test helpers
    def files(self, repo_id: str, rev: str = "main") -> dict[str, bytes]:
        repo = self.repos[repo_id]
        return repo.commits[repo.resolve(rev)]

    def add_repo(self, repo_id: str, files: dict[str, bytes], private: bool = False,
                 tags: tuple[str, ...] = ()) -> str:
        """A repo with one commit on main (e.g. an untagged dataset someone uploaded by hand)."""
        repo = self.repos.setdefault(repo_id, Repo(repo_id, private))
        sha = repo.commit(dict(files), "initial commit")
        repo.branches["main"] = sha
        for t in tags:
            repo.tags[t] = sha
        return sha

    # ------------------------------------------------------------------ request handling
    def handle(self, method: str, path: str, query: dict, headers, body: bytes) -> tuple[int, dict, bytes]:
        self.requests.append((method, path))
        for m, pattern, name in _ROUTES:
            match = pattern.match(path)
            if match and m == method:
                args = {k: unquote(v) for k, v in match.groupdict().items() if v is not None}
                user = self._user(headers)
                with self._lock:
                    return getattr(self, "_" + name)(
                        user=user, query=query, headers=headers, body=body, **args
                    )
        raise HubError(404, f"no route for {method} {path}")

    def _user(self, headers) -> str | None:
        auth = headers.get("authorization", "")
        if not auth.lower().startswith("bearer "):
            return None
        token = auth.split(" ", 1)[1].strip()
        if token not in self.tokens:
            raise HubError(401, "Invalid credentials in Authorization header")
        return self.tokens[token]

    def _repo(self, repo_id: str, user: str | None, write: bool = False) -> Repo:
        repo = self.repos.get(repo_id)
        owner = repo_id.split("/")[0]
        if repo is None or (repo.private and user != owner):
            raise HubError(401 if user is None else 404, "Repository not found", "RepoNotFound")
        if write and user != owner:
            raise HubError(403 if user else 401, f"You don't have the rights to write to {repo_id}")
        return repo

    def _commit_of(self, repo: Repo, rev: str) -> str:
        sha = repo.resolve(rev)
        if sha is None:
            raise HubError(404, f"Invalid rev id: {rev}", "RevisionNotFound")
        return sha

    @staticmethod
    def _json(obj, status: int = 200, extra: dict | None = None) -> tuple[int, dict, bytes]:
        return status, {"Content-Type": "application/json", **(extra or {})}, json.dumps(obj).encode()

    def _create_repo(self, user, body, **_):
        req = json.loads(body or b"{}")
        if user is None:
            raise HubError(401, "You must be authenticated to create a repo")
        repo_id = f"{req.get('organization') or user}/{req['name']}"
        if req.get("type") != "dataset":
            raise HubError(400, "this test hub holds datasets only")
        if repo_id.split("/")[0] != user:
            raise HubError(403, f"You don't have the rights to create a repo under {repo_id.split('/')[0]}")
        if repo_id in self.repos:
            raise HubError(409, "You already created this dataset repo", url=f"{self.url}/datasets/{repo_id}")
        self.add_repo(repo_id, {".gitattributes": b"*.parquet filter=lfs diff=lfs merge=lfs -text\n"},
                      private=req.get("visibility") == "private" or bool(req.get("private")))
        return self._json({"url": f"{self.url}/datasets/{repo_id}", "name": repo_id})

    def _validate_yaml(self, body, **_):
        content = json.loads(body)["content"]
        match = re.match(r"^---\n(.*?)\n---\n", content, re.S)
        try:
            meta = yaml.safe_load(match.group(1)) if match else None
        except yaml.YAMLError as exc:
            return self._json({"errors": [{"message": f"invalid YAML: {exc}"}]}, 400)
        if match and not isinstance(meta, dict):
            return self._json({"errors": [{"message": "metadata must be a mapping"}]}, 400)
        return self._json({"errors": [], "warnings": []})

    def _whoami(self, user, **_):
        if user is None:
            raise HubError(401, "Invalid username or password.")
        return self._json({"type": "user", "name": user, "auth": {"type": "access_token"}})

    def _repo_info(self, repo, user, rev="main", **_):
        r = self._repo(repo, user)
        sha = self._commit_of(r, rev)
        return self._json({"id": repo, "_id": repo, "sha": sha, "private": r.private, "tags": [],
                           "siblings": [{"rfilename": p} for p in sorted(r.commits[sha])]})

    def _refs(self, repo, user, **_):
        r = self._repo(repo, user)
        def refs(d, kind):
            return [{"name": n, "ref": f"refs/{kind}/{n}", "targetCommit": s} for n, s in sorted(d.items())]

        return self._json(
            {"branches": refs(r.branches, "heads"), "tags": refs(r.tags, "tags"), "converts": []}
        )

    @staticmethod
    def _entries(files: dict[str, bytes], prefix: str, recursive: bool) -> list[dict]:
        out, dirs = [], set()
        for p in sorted(files):
            if prefix and not p.startswith(prefix + "/"):
                continue
            rest = p[len(prefix) + 1:] if prefix else p
            parts = rest.split("/")
            for i in range(1, len(parts) if recursive else min(2, len(parts))):
                dirs.add("/".join(([prefix] if prefix else []) + parts[:i]))
            if recursive or len(parts) == 1:
                out.append({"type": "file", "path": p, "size": len(files[p]), "oid": git_blob_oid(files[p])})
        return [{"type": "directory", "path": d, "oid": hashlib.sha1(d.encode()).hexdigest()}
                for d in sorted(dirs)] + out

    def _tree(self, repo, user, rev, query, path="", **_):
        r = self._repo(repo, user)
        files = r.commits[self._commit_of(r, rev)]
        recursive = query.get("recursive", ["false"])[0].lower() in ("1", "true")
        return self._json(self._entries(files, path.strip("/"), recursive))

    def _paths_info(self, repo, user, rev, body, **_):
        r = self._repo(repo, user)
        files = r.commits[self._commit_of(r, rev)]
        wanted = parse_qs(body.decode()).get("paths", [])
        out = [{"type": "file", "path": p, "size": len(files[p]), "oid": git_blob_oid(files[p])}
               for p in wanted if p in files]
        out += [{"type": "directory", "path": p, "oid": hashlib.sha1(p.encode()).hexdigest()}
                for p in wanted if p not in files and any(f.startswith(p + "/") for f in files)]
        return self._json(out)

    def _preupload(self, repo, user, rev, body, **_):
        r = self._repo(repo, user, write=True)
        sha = r.resolve(rev)
        files = r.commits[sha] if sha else {}
        req = json.loads(body)
        return self._json({"files": [
            {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False,
             "oid": git_blob_oid(files[f["path"]]) if f["path"] in files else None} for f in req["files"]]})

    def _commit(self, repo, user, rev, body, **_):
        r = self._repo(repo, user, write=True)
        head = r.branches.get(rev)
        if head is None:
            raise HubError(404, f"Invalid rev id: {rev} (commits go to a branch)", "RevisionNotFound")
        files = dict(r.commits[head])
        summary = ""
        for line in body.splitlines():
            if not line.strip():
                continue
            item = json.loads(line)
            key, value = item["key"], item["value"]
            if key == "header":
                summary = value.get("summary", "")
                parent = value.get("parentCommit")
                if parent and parent != head:
                    raise HubError(412, f"parent commit {parent} is not the head of {rev}")
            elif key == "file":
                files[value["path"]] = base64.b64decode(value["content"])
            elif key == "deletedFile":
                files.pop(value["path"], None)
            elif key == "deletedFolder":
                files = {p: c for p, c in files.items() if not p.startswith(value["path"].rstrip("/") + "/")}
            else:
                raise HubError(400, f"this test hub takes regular files only, not {key!r}")
        sha = r.commit(files, summary)
        r.branches[rev] = sha
        return self._json({"commitUrl": f"{self.url}/datasets/{repo}/commit/{sha}", "commitOid": sha,
                           "pullRequestUrl": None})

    def _new_ref(self, repo, user, kind: str, name: str, start: str):
        r = self._repo(repo, user, write=True)
        refs = r.branches if kind == "heads" else r.tags
        if name in refs:
            raise HubError(409, f"Reference already exists: refs/{kind}/{name}")
        refs[name] = self._commit_of(r, start)
        return self._json({})

    def _drop_ref(self, repo, user, kind: str, name: str):
        r = self._repo(repo, user, write=True)
        if (r.branches if kind == "heads" else r.tags).pop(name, None) is None:
            raise HubError(404, f"Invalid rev id: {name}", "RevisionNotFound")
        return self._json({})

    def _create_branch(self, repo, user, name, body, **_):
        start = json.loads(body or b"{}").get("startingPoint") or "main"
        return self._new_ref(repo, user, "heads", name, start)

    def _delete_branch(self, repo, user, name, **_):
        return self._drop_ref(repo, user, "heads", name)

    def _create_tag(self, repo, user, rev, body, **_):
        return self._new_ref(repo, user, "tags", json.loads(body)["tag"], rev)

    def _delete_tag(self, repo, user, name, **_):
        return self._drop_ref(repo, user, "tags", name)

    def _resolve(self, repo, user, rev, path, **_):
        r = self._repo(repo, user)
        sha = self._commit_of(r, rev)
        data = r.commits[sha].get(path)
        if data is None:
            raise HubError(404, f"Entry not found: {path}", "EntryNotFound", commit=sha)
        return 200, {"Content-Type": "application/octet-stream", "ETag": f'"{git_blob_oid(data)}"',
                     "X-Repo-Commit": sha, "Accept-Ranges": "bytes"}, data


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_hub: HubServer

    def setup(self) -> None:
        super().setup()
        self.server_hub._conns.add(self.connection)

    def finish(self) -> None:
        self.server_hub._conns.discard(self.connection)
        with contextlib.suppress(OSError):
            super().finish()

    def log_message(self, *args) -> None:  # quiet: pytest shows failures, not every request
        pass

    def _body(self) -> bytes:
        if self.headers.get("transfer-encoding", "").lower() == "chunked":
            out = b""
            while True:
                size = int(self.rfile.readline().strip() or b"0", 16)
                if size == 0:
                    self.rfile.readline()
                    return out
                out += self.rfile.read(size)
                self.rfile.readline()
        return self.rfile.read(int(self.headers.get("content-length") or 0))

    def _serve(self, method: str) -> None:
        url = urlsplit(self.path)
        body = self._body() if method in ("POST", "PUT", "DELETE") else b""
        try:
            status, headers, payload = self.server_hub.handle(method, url.path, parse_qs(url.query),
                                                              self.headers, body)
        except HubError as e:
            status, payload = e.status, json.dumps({"error": e.message, **e.body}).encode()
            headers = {"Content-Type": "application/json", "X-Error-Message": e.message}
            if e.code:
                headers["X-Error-Code"] = e.code
            if e.commit:
                headers["X-Repo-Commit"] = e.commit
        self.send_response(status)
        for k, v in headers.items():
            self.send_header(k, v)
        self.send_header("Content-Length", str(len(payload)))
        self.end_headers()
        if method != "HEAD":
            self.wfile.write(payload)

    def do_GET(self) -> None:
        self._serve("GET")

    def do_HEAD(self) -> None:
        self._serve("HEAD")

    def do_POST(self) -> None:
        self._serve("POST")

    def do_DELETE(self) -> None:
        self._serve("DELETE")
