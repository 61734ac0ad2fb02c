#!/usr/bin/env python3
"""Checks the deployment files without a Docker engine or a cluster.

  scripts/check-deploy.py                  compose config + yamllint + JSON + the chart rendered
                                           (tests/deploy/chart-render, helm's template engine)
                                           for several value sets and checked: mounts, files
                                           named by flags, internal TLS (certificate names cover
                                           what the clients dial, the allow-lists admit the
                                           right identities, probes)
  scripts/check-deploy.py --bin-dir DIR    also: every flag, environment variable and port
                                           named in the compose files, Dockerfile and chart
                                           (templates and renderings) exists in the --help of
                                           the binary it is given to
  scripts/check-deploy.py --bin-dir DIR --run
                                           also: starts the services of the TLS renderings and
                                           of compose.tls.yaml with exactly their settings
                                           (paths moved to a temporary folder with certificates
                                           made by docker/make-dev-certs.sh for the chart's
                                           Certificates, free ports, backends routed to the
                                           local ports with the cluster names as TLS names),
                                           runs their probes' commands against them, and with
                                           internal TLS a capture through the gateway that a
                                           viewer must receive

Exits non-zero with one line per problem.
"""
import argparse
import atexit
import contextlib
import json
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMPOSE_FILES = [["docker/compose.yaml"], ["docker/compose.yaml", "docker/compose.cpu.yaml"],
                 ["docker/compose.yaml", "docker/compose.tls.yaml"],
                 ["docker/compose.yaml", "docker/compose.cpu.yaml", "docker/compose.tls.yaml",
                  "docker/compose.cpu-tls.yaml"]]
YAML_FILES = ["docker/compose.yaml", "docker/compose.cpu.yaml", "docker/compose.tls.yaml",
              "docker/compose.cpu-tls.yaml", "docker/prometheus/prometheus.yml",
              "docker/grafana/provisioning/datasources/prometheus.yaml",
              "docker/grafana/provisioning/dashboards/slamcast.yaml",
              "helm/slamcast/Chart.yaml", "helm/slamcast/values.yaml", ".yamllint.yaml"]
# Which binary receives the settings of each compose service / chart template / image target.
BINARY_OF = {"gateway": "slamcast-gateway", "model-server": "slamcast-model-server",
             "reconstruction": "slamcast-reconstruction", "reconstruction-cpu": "slamcast-reconstruction"}

problems = []


def problem(msg):
    problems.append(msg)


def env_to_flag(name):
    return "--" + name[len("SLAMCAST_"):].lower().replace("_", "-")


@contextlib.contextmanager
def token_secret_placeholder():
    secret = os.path.join(ROOT, "docker/secrets/token-secret")
    created = False
    if not os.path.exists(secret):  # compose wants the secret file to exist
        os.makedirs(os.path.dirname(secret), exist_ok=True)
        with open(secret, "w") as f:
            f.write("check-deploy-placeholder\n")
        created = True
    try:
        yield
    finally:
        if created:
            os.remove(secret)


def check_compose():
    with token_secret_placeholder():
        for files in COMPOSE_FILES:
            cmd = ["docker-compose"] + sum([["-f", os.path.join(ROOT, f)] for f in files], []) + ["config", "-q"]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                problem(f"docker-compose config {' '.join(files)}: {r.stderr.strip()}")


def check_compose_ring():
    """The gateway, the reconstruction and the model server route by one model-server list, which
    holds the model server's own address."""
    import yaml
    with open(os.path.join(ROOT, "docker/compose.yaml")) as f:
        services = yaml.safe_load(f)["services"]
    env = {name: spec.get("environment") or {} for name, spec in services.items()}
    rings = {"gateway": env["gateway"].get("SLAMCAST_MODEL_SERVER"),
             "reconstruction": env["reconstruction"].get("SLAMCAST_MODEL_SERVER"),
             "model-server": env["model-server"].get("SLAMCAST_PEERS")}
    if len(set(rings.values())) != 1:
        problem("docker/compose.yaml: the model-server lists differ: " + "; ".join(f"{c}: {r}" for c, r in rings.items()))
    own = env["model-server"].get("SLAMCAST_ADVERTISE_ADDRESS")
    if own not in (rings["model-server"] or "").split(","):
        problem(f"docker/compose.yaml: the model server's SLAMCAST_ADVERTISE_ADDRESS ({own}) is not in its SLAMCAST_PEERS")


def check_yaml_and_json():
    r = subprocess.run(["yamllint", "-c", os.path.join(ROOT, ".yamllint.yaml")] +
                       [os.path.join(ROOT, f) for f in YAML_FILES], capture_output=True, text=True)
    if r.returncode != 0:
        problem("yamllint:\n" + r.stdout.strip())
    for path in ["docker/grafana/dashboards/slamcast.json"]:
        try:
            with open(os.path.join(ROOT, path)) as f:
                json.load(f)
        except ValueError as e:
            problem(f"{path}: invalid JSON: {e}")


def check_chart_structure():
    """Go templates cannot be rendered without helm; check what can be checked."""
    tdir = os.path.join(ROOT, "helm/slamcast/templates")
    for name in sorted(os.listdir(tdir)):
        text = open(os.path.join(tdir, name)).read()
        opens = len(re.findall(r"\{\{-?\s*(if|range|with|define)\b", text))
        ends = len(re.findall(r"\{\{-?\s*end\s*-?\}\}", text))
        if opens != ends:
            problem(f"helm/slamcast/templates/{name}: {opens} blocks opened, {ends} closed")
        for m in re.finditer(r"\.Values\.([A-Za-z0-9_.]+)", text):
            if not values_has(m.group(1)):
                problem(f"helm/slamcast/templates/{name}: .Values.{m.group(1)} is not in values.yaml")


_values = None


def values_has(path):
    global _values
    if _values is None:
        import yaml
        with open(os.path.join(ROOT, "helm/slamcast/values.yaml")) as f:
            _values = yaml.safe_load(f)
    node = _values
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def settings_from_compose():
    """(binary, env var or flag, value) triples from the compose files."""
    import yaml
    out = []
    for path in sorted({f for files in COMPOSE_FILES for f in files}):
        with open(os.path.join(ROOT, path)) as f:
            doc = yaml.safe_load(f)
        for svc, spec in (doc.get("services") or {}).items():
            binary = BINARY_OF.get(svc)
            if not binary:
                continue
            for k, v in (spec.get("environment") or {}).items():
                if k.startswith("SLAMCAST_"):
                    out.append((binary, k, str(v), path))
            test = (spec.get("healthcheck") or {}).get("test") or []
            if len(test) > 1 and test[0] == "CMD":
                out += [(test[1], a, "", f"{path} {svc} healthcheck") for a in test[2:] if a.startswith("--")]
    return out


def settings_from_chart():
    out = []
    tdir = os.path.join(ROOT, "helm/slamcast/templates")
    for name in sorted(os.listdir(tdir)):
        component = name.split(".")[0]
        binary = BINARY_OF.get(component)
        text = open(os.path.join(tdir, name)).read()
        for m in re.finditer(r"name:\s*(SLAMCAST_[A-Z0-9_]+)", text):
            if binary:
                out.append((binary, m.group(1), "", f"helm/slamcast/templates/{name}"))
        if name == "_helpers.tpl":  # common env goes to every server
            for m in re.finditer(r"name:\s*(SLAMCAST_[A-Z0-9_]+)", text):
                for b in sorted(set(BINARY_OF.values())):
                    out.append((b, m.group(1), "", "helm/slamcast/templates/_helpers.tpl"))
    return out


def settings_from_dockerfile():
    out = []
    text = open(os.path.join(ROOT, "docker/Dockerfile")).read()
    stages = re.split(r"^FROM\s+", text, flags=re.M)
    for stage in stages[1:]:
        m = re.match(r"\S+\s+AS\s+(\S+)", stage)
        target = m.group(1) if m else ""
        binary = BINARY_OF.get(target)
        if not binary:
            continue
        for env in re.finditer(r"^ENV\s+(.*)$", stage, flags=re.M):
            for k, v in re.findall(r"(SLAMCAST_[A-Z0-9_]+)=(\S+)", env.group(1)):
                out.append((binary, k, v, f"docker/Dockerfile ({target})"))
        for hc in re.finditer(r'CMD \["(slamcast-[a-z-]+)"((?:, "[^"]*")*)\]', stage):
            tool = hc.group(1)
            for flag in re.findall(r'"(--[a-z-]+)"', hc.group(2)):
                out.append((tool, flag, "", f"docker/Dockerfile ({target}) HEALTHCHECK"))
    return out


def chart_ports():
    import yaml
    with open(os.path.join(ROOT, "helm/slamcast/values.yaml")) as f:
        values = yaml.safe_load(f)
    keys = {"gateway": "slamcast-gateway", "modelServer": "slamcast-model-server",
            "reconstruction": "slamcast-reconstruction"}
    return [(b, str(values[k][p]), f"helm/slamcast/values.yaml {k}.{p}") for k, b in keys.items()
            for p in ("port", "metricsPort")]


def check_against_help(bin_dir):
    helps = {}

    def help_of(binary):
        if binary not in helps:
            exe = os.path.join(bin_dir, binary)
            if not os.path.exists(exe):
                problem(f"{binary}: not found in {bin_dir}")
                helps[binary] = None
            else:
                r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=30)
                if r.returncode != 0:
                    problem(f"{binary} --help exited with {r.returncode}")
                helps[binary] = r.stdout + r.stderr
        return helps[binary]

    settings = settings_from_compose() + settings_from_chart() + settings_from_renderings() + \
        settings_from_dockerfile()
    if not settings:
        problem("no settings found in the deployment files")
    for binary, name, value, where in settings:
        text = help_of(binary)
        if text is None:
            continue
        if name.startswith("SLAMCAST_"):
            if name not in text:
                problem(f"{where}: {name} is not in `{binary} --help`")
            if env_to_flag(name) not in text:
                problem(f"{where}: {env_to_flag(name)} (for {name}) is not in `{binary} --help`")
            port = re.fullmatch(r"[^:]*:(\d+)", value or "")
            if name.endswith("LISTEN") and port and port.group(1) not in text:
                problem(f"{where}: port {port.group(1)} of {name} is not the default in `{binary} --help`")
        elif name not in text:
            problem(f"{where}: {name} is not in `{binary} --help`")
    for binary, port, where in chart_ports():
        text = help_of(binary)
        if text is not None and port not in text:
            problem(f"{where}: port {port} is not the default in `{binary} --help`")


# --- The chart, rendered -------------------------------------------------------------------------

TOKEN = "check-deploy-token-secret-of-32-bytes"
# Value sets the chart is rendered with: (name, release, namespace, values).
RENDER_CASES = [
    ("defaults", "slamcast", "default", {"tokenSecret": {"value": TOKEN}}),
    ("public-tls", "tele", "media", {
        "tokenSecret": {"existingSecret": "tele-token"},
        "gateway": {"tlsSecret": "tele-public-tls", "tlsServerName": "tele.example.org",
                    "ingress": {"enabled": True, "tlsSecret": "tele-public-tls"},
                    "autoscaling": {"enabled": False}},
        "metrics": {"serviceMonitor": {"enabled": True, "labels": {"release": "prometheus"}}}}),
    ("internal-tls-cert-manager", "tele", "prod", {
        "tokenSecret": {"value": TOKEN},
        "modelServer": {"replicas": 3, "ringReplicas": 2},
        "internalTls": {"enabled": True, "reloadInterval": "30s", "certManager": {"enabled": True}}}),
    ("internal-tls-cluster-issuer", "slamcast", "default", {
        "tokenSecret": {"value": TOKEN}, "clusterDomain": "corp.internal",
        "gateway": {"tlsSecret": "public-tls", "tlsProbeCa": ""},
        "internalTls": {"enabled": True, "certManager": {
            "enabled": True, "issuerRef": {"name": "corp-ca", "kind": "ClusterIssuer"}}}}),
    ("internal-tls-existing-secrets", "slamcast", "default", {
        "tokenSecret": {"value": TOKEN},
        "internalTls": {"enabled": True,
                        "secrets": {"gateway": "gw-mtls", "modelServer": "ms-mtls",
                                    "reconstruction": "rc-mtls", "healthcheck": "probe-mtls"},
                        "clientAllow": {"modelServer": ["slamcast.v1.Admin=cn:operator"]}}}),
]
# Value sets the chart must refuse, with (part of) its message.
REFUSED_CASES = [
    ("no token secret", {}, "set tokenSecret.value or tokenSecret.existingSecret"),
    ("short token secret", {"tokenSecret": {"value": "short"}}, "at least 32 characters"),
    ("a ring larger than the replicas", {"tokenSecret": {"value": TOKEN}, "modelServer": {"ringReplicas": 3}},
     "modelServer.ringReplicas must be between 1 and modelServer.replicas"),
]
TLS_KEYS = {"tls.crt", "tls.key", "ca.crt"}
# What each client calls on each backend, and what it must not be able to call.
LINKS = [  # (client component, env of its backend address, env prefix of its TLS files, backend, method)
    ("gateway", "SLAMCAST_MODEL_SERVER", "SLAMCAST_MODEL_SERVER_TLS", "model-server", "/slamcast.v1.Explore/Stream"),
    ("gateway", "SLAMCAST_RECONSTRUCTION", "SLAMCAST_RECONSTRUCTION_TLS", "reconstruction", "/slamcast.v1.Capture/Stream"),
    ("reconstruction", "SLAMCAST_MODEL_SERVER", "SLAMCAST_MODEL_SERVER_TLS", "model-server", "/slamcast.v1.Ingest/Stream"),
    # Handoffs of stored scenes between the replicas.
    ("model-server", "SLAMCAST_PEERS", "SLAMCAST_PEER_TLS", "model-server", "/slamcast.v1.Ingest/Stream"),
]
DENIED = [  # (client identity, server component, method)
    ("gateway", "model-server", "/slamcast.v1.Ingest/Stream"),
    ("reconstruction", "model-server", "/slamcast.v1.Explore/Stream"),
    ("healthcheck", "model-server", "/slamcast.v1.Ingest/Stream"),
    ("healthcheck", "model-server", "/slamcast.v1.Explore/Stream"),
    ("healthcheck", "reconstruction", "/slamcast.v1.Capture/Stream"),
    ("reconstruction", "reconstruction", "/slamcast.v1.Capture/Stream"),
    ("model-server", "model-server", "/slamcast.v1.Explore/Stream"),
    ("model-server", "reconstruction", "/slamcast.v1.Capture/Stream"),
]

_renderer = None


def chart_renderer():
    """Builds tests/deploy/chart-render (Go, GOPATH mode with Debian's sprig and yaml) once."""
    global _renderer
    if _renderer is None:
        if not shutil.which("go"):
            problem("go is not installed (scripts/install-deps.sh installs golang-go and the sprig package)")
            _renderer = ""
            return _renderer
        out_dir = tempfile.mkdtemp(prefix="slamcast-chart-render-")
        atexit.register(shutil.rmtree, out_dir, True)
        exe = os.path.join(out_dir, "chart-render")
        env = dict(os.environ, GO111MODULE="off", GOPATH="/usr/share/gocode",
                   GOCACHE=os.environ.get("GOCACHE", os.path.join(tempfile.gettempdir(), "slamcast-go-cache")))
        r = subprocess.run(["go", "build", "-o", exe, "."], cwd=os.path.join(ROOT, "tests/deploy/chart-render"),
                           env=env, capture_output=True, text=True)
        if r.returncode != 0:
            problem("building tests/deploy/chart-render failed:\n" + r.stderr.strip())
            exe = ""
        _renderer = exe
    return _renderer


def render_chart(release, namespace, values):
    import yaml
    exe = chart_renderer()
    if not exe:
        return None
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        yaml.safe_dump(values, f)
    try:
        r = subprocess.run([exe, "-release", release, "-namespace", namespace, "-f", f.name,
                            os.path.join(ROOT, "helm/slamcast")], capture_output=True, text=True)
    finally:
        os.remove(f.name)
    if r.returncode != 0:
        return r.stderr.strip() or f"chart-render exited with {r.returncode}"
    try:
        return [d for d in yaml.safe_load_all(r.stdout) if d]
    except yaml.YAMLError as e:
        return f"the rendering is not valid YAML: {e}"


_renderings = None


def renderings():
    """[(case name, values, documents)] of RENDER_CASES that rendered."""
    global _renderings
    if _renderings is None:
        _renderings = []
        for name, release, namespace, values in RENDER_CASES:
            docs = render_chart(release, namespace, values)
            if docs is None:
                break
            if isinstance(docs, str):
                problem(f"chart ({name}): {docs}")
                continue
            _renderings.append((name, values, docs))
        for name, values, message in REFUSED_CASES if _renderings else []:
            out = render_chart("slamcast", "default", values)
            if not isinstance(out, str) or message not in out:
                problem(f"chart ({name}): rendered without the error '{message}'")
    return _renderings


def pods(docs):
    """(component, pod spec, workload) of every Deployment and StatefulSet."""
    for d in docs:
        if d.get("kind") in ("Deployment", "StatefulSet"):
            labels = d["spec"]["template"]["metadata"]["labels"]
            yield labels.get("app.kubernetes.io/component", d["metadata"]["name"]), d["spec"]["template"]["spec"], d


def env_of(container):
    return {e["name"]: e.get("value") for e in container.get("env") or []}


def expanded_env(container, workload):
    """The SLAMCAST_ settings as the kubelet hands them to the first pod: $(VAR) references to
    earlier variables expanded, metadata.name being the pod's name."""
    known = {}
    out = {}
    for e in container.get("env") or []:
        field = ((e.get("valueFrom") or {}).get("fieldRef") or {}).get("fieldPath")
        value = f"{workload['metadata']['name']}-0" if field == "metadata.name" else e.get("value") or ""
        value = re.sub(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)", lambda m: known.get(m.group(1), m.group(0)), value)
        known[e["name"]] = value
        if e["name"].startswith("SLAMCAST_"):
            out[e["name"]] = value
    return out


def probes_of(container):
    return [(k, container[k]) for k in ("startupProbe", "readinessProbe", "livenessProbe") if k in container]


def secret_mounts(pod, container):
    """mount path -> secret name of the container's secret volumes."""
    volumes = {v["name"]: v for v in pod.get("volumes") or []}
    out = {}
    for m in container.get("volumeMounts") or []:
        secret = (volumes.get(m["name"]) or {}).get("secret")
        if secret:
            out[m["mountPath"].rstrip("/")] = secret["secretName"]
    return out


def secret_keys(docs, values, secret_name):
    """Keys a secret has: rendered Secrets and cert-manager Certificates tell, others are assumed
    to be what the values promise (the token secret, kubernetes.io/tls with ca.crt)."""
    for d in docs:
        if d.get("kind") == "Secret" and d["metadata"]["name"] == secret_name:
            return set((d.get("stringData") or {}).keys()) | set((d.get("data") or {}).keys())
        if d.get("kind") == "Certificate" and d["spec"]["secretName"] == secret_name:
            return set(TLS_KEYS)
    if secret_name == values.get("tokenSecret", {}).get("existingSecret"):
        return {"token-secret"}
    return set(TLS_KEYS)


def certificate_for(docs, secret_name):
    for d in docs:
        if d.get("kind") == "Certificate" and d["spec"]["secretName"] == secret_name:
            return d
    return None


def dns_match(pattern, name):
    """A certificate's DNS name against a host name (RFC 6125: '*' only as the whole left label)."""
    pattern, name = pattern.lower().rstrip("."), name.lower().rstrip(".")
    if pattern.startswith("*."):
        head, _, rest = name.partition(".")
        return bool(head) and rest == pattern[2:]
    return pattern == name


def glob_match(pattern, text):
    return re.fullmatch(".*".join(re.escape(p) for p in pattern.split("*")), text, flags=re.S) is not None


def parse_allow_rule(rule):
    """(service, method, kind, pattern) like rpc::ClientAllowList."""
    service = method = ""
    pattern = rule
    eq = rule.find("=")
    if eq >= 0 and ":" not in rule[:eq]:
        scope = rule[:eq].lstrip("/")
        pattern = rule[eq + 1:]
        service, _, method = scope.partition("/")
    kind = ""
    head, sep, rest = pattern.partition(":")
    if sep and head.lower() in ("dns", "uri", "cn"):
        kind, pattern = head.lower(), rest
    return service, method, kind, pattern


def allowed(rules, method, identity):
    """Would a server with these --tls-client-allow rules admit `identity` (dns, cn, uris) to
    `method`? The same decision as rpc::ClientAllowList::check."""
    if not rules:
        return True
    service, _, name = method.lstrip("/").partition("/")
    parsed = [parse_allow_rule(r) for r in rules]
    applicable = [r for r in parsed if r[0] == service and r[1] and r[1] == name]
    applicable = applicable or [r for r in parsed if r[0] == service and not r[1]]
    if not applicable and service != "grpc.health.v1.Health":
        applicable = [r for r in parsed if not r[0]]
    if not applicable:
        return True
    for _, _, kind, pattern in applicable:
        if kind in ("", "dns") and any(glob_match(pattern.lower(), d.lower()) for d in identity["dns"]):
            return True
        if kind in ("", "uri") and any(glob_match(pattern, u) for u in identity["uris"]):
            return True
        if kind in ("", "cn") and identity["cn"] and glob_match(pattern, identity["cn"]):
            return True
    return False


def identity_of(cert):
    spec = cert["spec"]
    return {"dns": spec.get("dnsNames") or [], "cn": spec.get("commonName") or "", "uris": spec.get("uris") or []}


def check_rendering(case, values, docs):
    where = f"chart ({case})"
    seen = set()
    for d in docs:
        for key in ("apiVersion", "kind"):
            if not d.get(key):
                problem(f"{where}: a document without {key}")
        name = (d.get("metadata") or {}).get("name")
        if not name:
            problem(f"{where}: a {d.get('kind')} without metadata.name")
        elif (d.get("kind"), name) in seen:
            problem(f"{where}: {d.get('kind')} {name} rendered twice")
        seen.add((d.get("kind"), name))
    services = {d["metadata"]["name"]: d for d in docs if d.get("kind") == "Service"}
    components = {}
    for component, pod, workload in pods(docs):
        volumes = {v["name"]: v for v in pod.get("volumes") or []}
        claims = {c["metadata"]["name"] for c in workload["spec"].get("volumeClaimTemplates") or []}
        for c in pod["containers"]:
            cw = f"{where}: {workload['kind']} {workload['metadata']['name']} container {c['name']}"
            names = [e["name"] for e in c.get("env") or []]
            for n in sorted({n for n in names if names.count(n) > 1}):
                problem(f"{cw}: {n} is set twice")
            for e in c.get("env") or []:
                if "value" in e and not isinstance(e["value"], str):
                    problem(f"{cw}: {e['name']} is not a string ({e['value']!r}); Kubernetes wants strings")
                elif re.fullmatch(r"[0-9.]+e[+-][0-9]+", e.get("value") or ""):
                    problem(f"{cw}: {e['name']}={e['value']}: a number from the values printed as a float "
                            "(| int64 before | quote)")
            mounts = {}
            for m in c.get("volumeMounts") or []:
                if m["name"] not in volumes and m["name"] not in claims:
                    problem(f"{cw}: volumeMount {m['name']} names no volume")
                if m.get("subPath") and "secret" in volumes.get(m["name"], {}):
                    problem(f"{cw}: secret {m['name']} mounted with subPath: renewed certificates never arrive")
                if m["mountPath"] in mounts:
                    problem(f"{cw}: two mounts at {m['mountPath']}")
                mounts[m["mountPath"]] = m["name"]
            secrets = secret_mounts(pod, c)
            files = [(f"env {k}", v) for k, v in env_of(c).items() if isinstance(v, str) and v.startswith("/etc/")]
            for pname, probe in probes_of(c):
                files += [(f"{pname} {a}", a) for a in (probe.get("exec") or {}).get("command", [])
                          if a.startswith("/etc/")]
            for what, path in files:
                mount = os.path.dirname(path)
                if mount not in secrets:
                    problem(f"{cw}: {what}: {path} is not in a mounted secret")
                    continue
                keys = secret_keys(docs, values, secrets[mount])
                if os.path.basename(path) not in keys:
                    problem(f"{cw}: {what}: secret {secrets[mount]} has no key {os.path.basename(path)} "
                            f"(has {', '.join(sorted(keys))})")
            components[component] = (pod, c, env_of(c), secrets)
    check_ring(where, values, docs, components)
    if values.get("internalTls", {}).get("enabled"):
        check_internal_tls(where, values, docs, components, services)
    else:
        for component, (_, c, env, _) in components.items():
            if any(k.startswith("SLAMCAST_MODEL_SERVER_TLS") or k == "SLAMCAST_TLS_CLIENT_CA" for k in env):
                problem(f"{where}: {component} has internal TLS settings while internalTls is off")
    gateway = components.get("gateway")
    if gateway:
        _, c, env, _ = gateway
        serves_tls = "SLAMCAST_TLS_CERT" in env
        for pname, probe in probes_of(c):
            if serves_tls and "grpc" in probe:
                problem(f"{where}: gateway {pname} is kubelet's plaintext gRPC probe, but the gateway serves TLS")
    for d in docs:
        if d.get("kind") == "Certificate":
            check_issuer(where, values, docs, d)


def check_ring(where, values, docs, components):
    """The gateway, the reconstruction and the model servers route by one model-server ring, and
    each model-server pod's own address (its stable name) is in it exactly when the ring counts it."""
    rings = {c: components[c][2].get(k) for c, k in (("gateway", "SLAMCAST_MODEL_SERVER"),
                                                    ("reconstruction", "SLAMCAST_MODEL_SERVER"),
                                                    ("model-server", "SLAMCAST_PEERS")) if c in components}
    if len(set(rings.values())) != 1:
        problem(f"{where}: the model-server rings differ: " + "; ".join(f"{c}: {r}" for c, r in rings.items()))
    if "model-server" not in components:
        return
    pod, container, env, _ = components["model-server"]
    sets = [d for d in docs if d.get("kind") == "StatefulSet"]
    advertise = env.get("SLAMCAST_ADVERTISE_ADDRESS") or ""
    if not sets or "$(POD_NAME)" not in advertise:
        problem(f"{where}: model-server: SLAMCAST_ADVERTISE_ADDRESS ({advertise!r}) does not name the pod ($(POD_NAME))")
        return
    refs = {e["name"]: ((e.get("valueFrom") or {}).get("fieldRef") or {}).get("fieldPath") for e in container.get("env") or []}
    if refs.get("POD_NAME") != "metadata.name":
        problem(f"{where}: model-server: POD_NAME is not the pod's metadata.name")
    names = [e["name"] for e in container.get("env") or []]
    if "POD_NAME" in names and names.index("POD_NAME") > names.index("SLAMCAST_ADVERTISE_ADDRESS"):
        problem(f"{where}: model-server: POD_NAME must come before SLAMCAST_ADVERTISE_ADDRESS ($(VAR) expansion)")
    peers = (env.get("SLAMCAST_PEERS") or "").split(",")
    replicas = int(sets[0]["spec"]["replicas"])
    ring = int(values.get("modelServer", {}).get("ringReplicas") or 0) or replicas
    for i in range(replicas):
        own = advertise.replace("$(POD_NAME)", f"{sets[0]['metadata']['name']}-{i}")
        if (own in peers) != (i < ring):
            problem(f"{where}: model-server pod {i} ({own}) is {'not ' if i < ring else ''}in the ring {peers}")


def check_issuer(where, values, docs, cert):
    ref = cert["spec"].get("issuerRef") or {}
    if ref.get("kind", "Issuer") == "Issuer":
        issuers = {d["metadata"]["name"]: d for d in docs if d.get("kind") == "Issuer"}
        if ref.get("name") not in issuers and ref.get("name") != values["internalTls"]["certManager"]["issuerRef"].get("name"):
            problem(f"{where}: Certificate {cert['metadata']['name']} names Issuer {ref.get('name')}, "
                    "which is neither rendered nor given in the values")
        issuer = issuers.get(ref.get("name"))
        if issuer and "ca" in issuer["spec"]:
            ca_secret = issuer["spec"]["ca"]["secretName"]
            ca = certificate_for(docs, ca_secret)
            if not ca or not ca["spec"].get("isCA"):
                problem(f"{where}: CA Issuer {ref['name']} uses secret {ca_secret}, which no CA Certificate writes")


def check_internal_tls(where, values, docs, components, services):
    for needed in ("gateway", "model-server", "reconstruction"):
        if needed not in components:
            problem(f"{where}: no {needed} workload")
            return

    def cert_at(component, path):
        secrets = components[component][3]
        secret = secrets.get(os.path.dirname(path or ""))
        return secret, (certificate_for(docs, secret) if secret else None)

    certificates = values["internalTls"].get("certManager", {}).get("enabled")
    idents = {}
    for component in ("gateway", "model-server", "reconstruction"):
        env = components[component][2]
        key = "SLAMCAST_TLS_CERT" if component != "gateway" else "SLAMCAST_MODEL_SERVER_TLS_CERT"
        secret, cert = cert_at(component, env.get(key))
        if certificates and not cert:
            problem(f"{where}: {component}: {key} is in secret {secret}, which no Certificate writes")
        if cert:
            idents[component] = identity_of(cert)
    # Servers: certificate, key and client CA from one secret.
    for component in ("model-server", "reconstruction"):
        env = components[component][2]
        for k in ("SLAMCAST_TLS_CERT", "SLAMCAST_TLS_KEY", "SLAMCAST_TLS_CLIENT_CA", "SLAMCAST_TLS_CLIENT_ALLOW"):
            if not env.get(k):
                problem(f"{where}: {component} has no {k}")
        if len({os.path.dirname(env.get(k) or "") for k in ("SLAMCAST_TLS_CERT", "SLAMCAST_TLS_KEY")}) != 1:
            problem(f"{where}: {component}: certificate and key come from different secrets")
        if not env.get("SLAMCAST_TLS_RELOAD_INTERVAL"):
            problem(f"{where}: {component} has no SLAMCAST_TLS_RELOAD_INTERVAL")
    # Links: the client presents a certificate, trusts the CA and checks a name the server's has.
    for client, address_env, tls, backend, method in LINKS:
        env = components[client][2]
        lw = f"{where}: {client} -> {backend}"
        for suffix in ("_CA", "_CERT", "_KEY"):
            if not env.get(tls + suffix):
                problem(f"{lw}: {tls + suffix} is not set")
        if len({os.path.dirname(env.get(tls + s) or "") for s in ("_CERT", "_KEY")}) != 1:
            problem(f"{lw}: certificate and key come from different secrets")
        server_env = components[backend][2]
        _, server_cert = cert_at(backend, server_env.get("SLAMCAST_TLS_CERT"))
        _, client_cert = cert_at(client, env.get(tls + "_CERT"))
        override = env.get(tls + "_SERVER_NAME")
        names = [override] if override else []  # the names the client checks the certificate for
        for address in (env.get(address_env) or "").split(","):
            if address.startswith("dns:///"):
                if not override:
                    problem(f"{lw}: {address} resolves to pod IPs, so {tls}_SERVER_NAME must name "
                            "the certificate")
                host = address[len("dns:///"):].rsplit(":", 1)[0]
                if host.split(".")[0] not in services:
                    problem(f"{lw}: {address} is no Service of the release")
            elif address:
                host = address.rsplit(":", 1)[0]
                if not override:
                    names.append(host)
                check_pod_address(lw, docs, services, host)
        if server_cert:
            sans = server_cert["spec"].get("dnsNames") or []
            for n in names:
                if not any(dns_match(p, n) for p in sans):
                    problem(f"{lw}: the {backend} certificate ({', '.join(sans)}) does not cover {n}, "
                            "which the client checks")
        if client_cert and certificates:
            if client_cert["spec"]["issuerRef"] != (server_cert or client_cert)["spec"]["issuerRef"]:
                problem(f"{lw}: the certificates come from different issuers")
            rules = split_rules(server_env.get("SLAMCAST_TLS_CLIENT_ALLOW"))
            if not allowed(rules, method, identity_of(client_cert)):
                problem(f"{lw}: the {backend}'s --tls-client-allow ({', '.join(rules)}) refuses {client} "
                        f"for {method}")
    # Identities that must be refused.
    probe_cert = certificate_for(docs, components["model-server"][3].get("/etc/slamcast/healthcheck-tls", ""))
    if probe_cert:
        idents["healthcheck"] = identity_of(probe_cert)
    for who, server, method in DENIED:
        if who in idents:
            rules = split_rules(components[server][2].get("SLAMCAST_TLS_CLIENT_ALLOW"))
            if allowed(rules, method, idents[who]):
                problem(f"{where}: the {server}'s --tls-client-allow ({', '.join(rules)}) admits {who} to {method}")
    # Probes of the mTLS servers: healthcheck with a client certificate and a name the server has.
    for component in ("model-server", "reconstruction"):
        _, c, env, _ = components[component]
        _, server_cert = cert_at(component, env.get("SLAMCAST_TLS_CERT"))
        for pname, probe in probes_of(c):
            argv = (probe.get("exec") or {}).get("command")
            pw = f"{where}: {component} {pname}"
            if not argv:
                problem(f"{pw}: not an exec probe with slamcast-healthcheck (kubelet's gRPC probe has no TLS)")
                continue
            opts = dict(zip(argv[1::1], argv[2::1]))
            for flag in ("--tls-cert", "--tls-key", "--tls-ca", "--tls-server-name"):
                if flag not in opts:
                    problem(f"{pw}: no {flag}")
            if "--tls" not in argv:
                problem(f"{pw}: no --tls")
            if server_cert and opts.get("--tls-server-name") and not any(
                    dns_match(p, opts["--tls-server-name"]) for p in server_cert["spec"].get("dnsNames") or []):
                problem(f"{pw}: --tls-server-name {opts['--tls-server-name']} is not in the {component} certificate")
            _, cert = cert_at(component, opts.get("--tls-cert"))
            rules = split_rules(env.get("SLAMCAST_TLS_CLIENT_ALLOW"))
            if cert and not allowed(rules, "/grpc.health.v1.Health/Check", identity_of(cert)):
                problem(f"{pw}: the probe's certificate may not call Health/Check")
            port = opts.get("--address", "").rsplit(":", 1)[-1]
            if port and port not in env.get("SLAMCAST_LISTEN", ""):
                problem(f"{pw}: probes port {port}, the server listens on {env.get('SLAMCAST_LISTEN')}")


def split_rules(text):
    return [r for r in (text or "").split(",") if r]


def check_pod_address(where, docs, services, host):
    """HOST is POD.HEADLESS.NAMESPACE.svc.DOMAIN of a StatefulSet pod the chart makes."""
    parts = host.split(".")
    if len(parts) < 5 or parts[3] != "svc":
        problem(f"{where}: {host} is not a pod name of a headless service")
        return
    pod, svc = parts[0], parts[1]
    sets = [d for d in docs if d.get("kind") == "StatefulSet" and d["spec"].get("serviceName") == svc]
    if svc not in services or not sets:
        problem(f"{where}: {host}: no StatefulSet behind headless service {svc}")
        return
    name, _, index = pod.rpartition("-")
    if name != sets[0]["metadata"]["name"] or not index.isdigit() or int(index) >= int(sets[0]["spec"]["replicas"]):
        problem(f"{where}: {host} is not a pod of StatefulSet {sets[0]['metadata']['name']} "
                f"({sets[0]['spec']['replicas']} replicas)")


def check_chart_renderings():
    for case, values, docs in renderings():
        check_rendering(case, values, docs)


def settings_from_renderings():
    out = []
    for case, _, docs in renderings():
        for component, pod, workload in pods(docs):
            binary = BINARY_OF.get(component)
            for c in pod["containers"]:
                where = f"chart ({case}) {workload['metadata']['name']}"
                if binary:
                    out += [(binary, k, v or "", where) for k, v in env_of(c).items() if k.startswith("SLAMCAST_")]
                for pname, probe in probes_of(c):
                    argv = (probe.get("exec") or {}).get("command") or []
                    if argv:
                        out += [(argv[0], a, "", f"{where} {pname}") for a in argv[1:] if a.startswith("--")]
    return out


# --- The services started with the rendered settings (--run) ----------------------------------

START_ORDER = ["model-server", "reconstruction", "gateway"]
ran = []  # what --run started and what its probe answered


def make_certs(out_dir, identities):
    """docker/make-dev-certs.sh: out_dir/NAME/{tls.crt,tls.key,ca.crt} for {NAME: [DNS...]}."""
    cmd = [os.path.join(ROOT, "docker/make-dev-certs.sh"), out_dir] + \
        [f"{n}={','.join(d)}" for n, d in identities.items()]
    r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, SLAMCAST_DEV_CERT_DAYS="2"))
    if r.returncode != 0:
        problem(f"make-dev-certs.sh failed: {r.stderr.strip()}")
        return False
    return True


def localise(where, env, mounts, data_dir):
    """The settings of a container for this machine: mounted paths moved to their copies, free
    ports, the CPU backend (no GPU here)."""
    out = {}
    for k, v in env.items():
        v = v or ""
        if k in ("SLAMCAST_LISTEN", "SLAMCAST_METRICS_LISTEN"):
            v = "127.0.0.1:0"
        elif k == "SLAMCAST_MODEL_DATA_DIR":
            v = data_dir
        elif k == "SLAMCAST_DEVICE":
            v = "cpu"
        else:
            v = localise_arg(v, mounts)
        if re.match(r"/(etc|run|var)/", v):
            problem(f"{where}: {k}={v} is in no mounted volume")
        out[k] = v
    return out


def localise_arg(arg, mounts):
    for container_dir, host_dir in sorted(mounts.items(), key=lambda m: -len(m[0])):
        if arg.startswith(container_dir + "/"):
            return host_dir + arg[len(container_dir):]
    return arg


class Running:
    def __init__(self, where, exe, env, log_path):
        self.where = where
        child_env = {k: v for k, v in os.environ.items() if not k.startswith("SLAMCAST_")}
        child_env.update(env)
        self.log = open(log_path, "w+")
        self.proc = subprocess.Popen([exe], env=child_env, stdout=subprocess.PIPE, stderr=self.log, text=True)
        self.port = None
        # Generous: on a loaded two-core CI machine a service can take tens of seconds to start;
        # one that fails to start exits, and is reported at once.
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.5)
            if ready:
                line = self.proc.stdout.readline()
                if not line:
                    break
                m = re.match(r"listening on \S+:(\d+)", line)
                if m:
                    self.port = int(m.group(1))
                    return
            elif self.proc.poll() is not None:
                break
        self.stop()
        self.log.seek(0)
        problem(f"{where}: did not start with the rendered settings:\n    " +
                "\n    ".join(self.log.read().strip().splitlines()[-8:]))

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def run_probe(bin_dir, argv, mounts, port):
    """(the command as run, exit code, output)."""
    argv = [localise_arg(a, mounts) for a in argv]
    argv = [re.sub(r"^127\.0\.0\.1:\d+$", f"127.0.0.1:{port}", a) for a in argv]
    exe = os.path.join(bin_dir, os.path.basename(argv[0]))
    r = subprocess.run([exe] + argv[1:], capture_output=True, text=True, timeout=90)
    return " ".join(argv), r.returncode, (r.stdout + r.stderr).strip()


def route_locally(env, ports):
    """Backend addresses -> the ports of the services started here. The name the client checks
    the backend's certificate for stays the one it dials in the cluster (the first replica's),
    given as --…-tls-server-name."""
    env = dict(env)
    for prefix, backend in (("SLAMCAST_MODEL_SERVER", "model-server"), ("SLAMCAST_RECONSTRUCTION", "reconstruction")):
        if not env.get(prefix) or backend not in ports:
            continue
        first = env[prefix].split(",")[0]
        host = (first[len("dns:///"):] if first.startswith("dns:///") else first).rsplit(":", 1)[0]
        env[prefix] = f"127.0.0.1:{ports[backend]}"
        if any(k.startswith(prefix + "_TLS_") for k in env):
            env.setdefault(prefix + "_TLS_SERVER_NAME", host)
    return env


def run_chain(where, bin_dir, gateway_env, gateway_port, tmp):
    """A synthetic capture through the gateway, reconstruction and model server, and a viewer
    that must receive the whole model: every internal link with the settings under test."""
    tools = {t: os.path.join(bin_dir, t) for t in ("slamcast-token", "slamcast-capture", "slamcast-explore")}
    for tool, exe in tools.items():
        if not os.path.exists(exe):
            problem(f"{where}: {tool} not found in {bin_dir} (needed for the capture-to-viewer run)")
            return
    scene = "deploy-check"
    tokens = {}
    for role in ("capture", "explore"):
        r = subprocess.run([tools["slamcast-token"], "--secret-file", gateway_env["SLAMCAST_TOKEN_SECRET_FILE"],
                            "--scene", scene, "--role", role, "--ttl", "600"], capture_output=True, text=True, timeout=30)
        if r.returncode != 0:
            problem(f"{where}: slamcast-token failed: {r.stderr.strip()}")
            return
        tokens[role] = os.path.join(tmp, f"{role}.token")
        with open(tokens[role], "w") as f:
            f.write(r.stdout.strip())
    target = f"127.0.0.1:{gateway_port}"
    summary = os.path.join(tmp, "explore.json")
    steps = [
        ("capture", [tools["slamcast-capture"], "--synthetic", "--frames", "10", "--rate", "0", "-q",
                     "--target", target, "--token-file", tokens["capture"], "--scene", scene]),
        ("explore", [tools["slamcast-explore"], "--target", target, "--token-file", tokens["explore"],
                     "--scene", scene, "--wait-for-scene", "30s", "--timeout", "60s", "--progress-interval", "60s",
                     "--summary-json", summary]),
    ]
    for name, argv in steps:
        try:
            r = subprocess.run(argv, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            problem(f"{where}: {name} did not finish within 120 s")
            return
        if r.returncode != 0:
            problem(f"{where}: {name} through the gateway exited with {r.returncode}:\n    " +
                    "\n    ".join((r.stdout + r.stderr).strip().splitlines()[-6:]))
            return
    with open(summary) as f:
        blocks = json.load(f).get("local_blocks", 0)
    if not blocks:
        problem(f"{where}: the viewer received no blocks")
    ran.append(f"{where}: capture -> gateway -> reconstruction -> model server -> gateway -> viewer: "
               f"{blocks} blocks")


def run_services(where, bin_dir, services, tmp):
    """services: {component: (env, mounts, probe argv or None)}; starts them in START_ORDER, each
    one's backends routed to the ones started before, runs each probe (for mutual TLS servers a
    probe without a client certificate must fail), then, with internal TLS, run_chain."""
    running = []
    ports = {}
    try:
        for component in START_ORDER:
            if component not in services:
                continue
            env, mounts, probe = services[component]
            sw = f"{where} {component}"
            data_dir = os.path.join(tmp, f"data-{component}")
            os.makedirs(data_dir, exist_ok=True)
            local = route_locally(localise(sw, env, mounts, data_dir), ports)
            svc = Running(sw, os.path.join(bin_dir, BINARY_OF[component]), local,
                          os.path.join(tmp, f"{component}.log"))
            running.append(svc)
            if svc.port is None:
                continue
            ports[component] = svc.port
            argv = probe or ["slamcast-healthcheck", "--address", "127.0.0.1:0"]
            command, rc, text = run_probe(bin_dir, argv, mounts, svc.port)
            ran.append(f"{sw}: {text.splitlines()[-1] if text else rc}")
            if rc != 0:
                problem(f"{sw}: the probe `{command}` failed: {text}")
            if "--tls-cert" in argv:
                drop = {i + d for i, a in enumerate(argv) if a in ("--tls-cert", "--tls-key") for d in (0, 1)}
                anonymous = [a for i, a in enumerate(argv) if i not in drop]
                command, rc, text = run_probe(bin_dir, anonymous, mounts, svc.port)
                if rc == 0 or "SERVING" in text:
                    problem(f"{sw}: `{command}` (no client certificate) was answered: {text}")
            if svc.proc.poll() is not None:
                problem(f"{sw}: exited with {svc.proc.returncode} after its probe")
        gateway_env = route_locally(localise(where, services["gateway"][0], services["gateway"][1], tmp), ports) \
            if "gateway" in services else {}
        if len(ports) == len(START_ORDER) and gateway_env.get("SLAMCAST_MODEL_SERVER_TLS_CERT"):
            run_chain(where, bin_dir, gateway_env, ports["gateway"], tmp)
    finally:
        for svc in reversed(running):
            svc.stop()


def run_chart_services(bin_dir):
    """The renderings with TLS whose secrets can be made here: cert-manager's Certificates (with
    the chart's CA) and the gateway's public certificate (for gateway.tlsServerName)."""
    for case, values, docs in renderings():
        cert_manager = values.get("internalTls", {}).get("certManager", {})
        if cert_manager.get("issuerRef", {}).get("name"):
            continue  # the same services as the chart's-CA case, another issuer
        if not cert_manager.get("enabled") and not values.get("gateway", {}).get("tlsSecret"):
            continue
        tmp = tempfile.mkdtemp(prefix="slamcast-deploy-run-")
        try:
            certs = {d["spec"]["secretName"]: d["spec"]["dnsNames"] for d in docs
                     if d.get("kind") == "Certificate" and not d["spec"].get("isCA")}
            public = values.get("gateway", {}).get("tlsSecret")
            if public:
                certs[public] = [values["gateway"].get("tlsServerName") or "slamcast.example.com"]
            if not make_certs(os.path.join(tmp, "secrets"), certs):
                return
            token = values.get("tokenSecret", {}).get("existingSecret")
            secrets = {token: {"token-secret": TOKEN + "\n"}} if token else {}
            secrets.update({d["metadata"]["name"]: d.get("stringData") or {} for d in docs if d.get("kind") == "Secret"})
            for name, data in secrets.items():
                sdir = os.path.join(tmp, "secrets", name)
                os.makedirs(sdir, exist_ok=True)
                for k, v in data.items():
                    with open(os.path.join(sdir, k), "w") as f:
                        f.write(v)
            services = {}
            for component, pod, workload in pods(docs):
                c = pod["containers"][0]
                mounts = {path: os.path.join(tmp, "secrets", secret)
                          for path, secret in secret_mounts(pod, c).items()}
                probe = next(((p.get("exec") or {}).get("command") for n, p in probes_of(c)
                              if n == "readinessProbe"), None)
                services[component] = (expanded_env(c, workload), mounts, probe)
            run_services(f"chart ({case}) run", bin_dir, services, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def run_compose_services(bin_dir):
    import yaml
    files = COMPOSE_FILES[-1]  # CPU + TLS: the services this machine can run
    tmp = tempfile.mkdtemp(prefix="slamcast-deploy-run-")
    try:
        with open(os.path.join(tmp, "token-secret"), "w") as f:
            f.write(TOKEN + "\n")
        cmd = ["docker-compose"] + sum([["-f", os.path.join(ROOT, f)] for f in files], []) + ["config"]
        with token_secret_placeholder():
            r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            return  # check_compose reports it
        config = yaml.safe_load(r.stdout)
        tls_dir = os.path.join(ROOT, "docker/secrets/tls")
        if not make_certs(os.path.join(tmp, "tls"), {}):
            return
        services = {}
        for name, spec in config["services"].items():
            component = "reconstruction" if name == "reconstruction-cpu" else name
            if component not in BINARY_OF or (spec.get("profiles") and name == "reconstruction"):
                continue
            mounts = {"/run/secrets": tmp}
            for v in spec.get("volumes") or []:
                source, target = (v["source"], v["target"]) if isinstance(v, dict) else v.split(":")[:2]
                if source.startswith(tls_dir):
                    mounts[target] = os.path.join(tmp, "tls") + source[len(tls_dir):]
            test = (spec.get("healthcheck") or {}).get("test") or []
            probe = test[1:] if test[:1] == ["CMD"] else None
            env = {k: str(v) for k, v in (spec.get("environment") or {}).items()}
            services[component] = (env, mounts, probe)
        run_services(f"compose ({' + '.join(os.path.basename(f) for f in files)}) run", bin_dir, services, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin-dir", help="directory with the built slamcast binaries")
    ap.add_argument("--run", action="store_true", help="start the services with the rendered settings (needs --bin-dir)")
    args = ap.parse_args()
    if args.run and not args.bin_dir:
        ap.error("--run needs --bin-dir")
    for tool in ("docker-compose", "yamllint"):
        if not shutil.which(tool):
            problem(f"{tool} is not installed (scripts/install-deps.sh installs it)")
    if not problems:
        check_compose()
        check_compose_ring()
        check_yaml_and_json()
    check_chart_structure()
    check_chart_renderings()
    if args.bin_dir:
        check_against_help(args.bin_dir)
    if args.run and not problems:
        run_chart_services(args.bin_dir)
        run_compose_services(args.bin_dir)
    for line in ran:
        print("check-deploy: ran", line)
    for p in problems:
        print("check-deploy:", p)
    if problems:
        return 1
    print("check-deploy: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
