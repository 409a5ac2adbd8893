#!/usr/bin/env python3
"""Consistency checks of deploy/ that schema validators cannot make (.ci/container.sh).

Schemas (kubernetes-validate, check-jsonschema's compose-spec) say each file is well formed;
this says the files agree with each other and with the daemon:

- Kubernetes: selectors match pod labels, every mount has a volume, every referenced
  ConfigMap/Secret/PVC/key is defined, probes name a declared port, kustomization resources
  exist;
- compose: bind-mounted files exist, Prometheus' rule files exist;
- Grafana: the dashboard's datasource uid is the provisioned one, panel ids are unique;
- metric names: every smagrip_* name used by the dashboard and the alert rules is exported by
  the daemon (`--metrics FILE`: a /metrics scrape; without it, names are read from
  src/server/metrics.rs).

Usage: deploy/check-deploy.py [--metrics FILE]   (needs pyyaml)
"""

import argparse
import json
import pathlib
import re
import sys

import yaml

DEPLOY = pathlib.Path(__file__).resolve().parent
ROOT = DEPLOY.parent
errors: list[str] = []


def err(msg: str) -> None:
    errors.append(msg)


def load_all(path: pathlib.Path) -> list[dict]:
    return [d for d in yaml.safe_load_all(path.read_text()) if d is not None]


def check_k8s() -> None:
    k8s = DEPLOY / "k8s"
    kust = yaml.safe_load((k8s / "kustomization.yaml").read_text())
    docs = []
    for res in kust["resources"]:
        p = k8s / res
        if not p.exists():
            err(f"k8s/kustomization.yaml: resource {res} does not exist")
            continue
        docs += [(res, d) for d in load_all(p)]
    # Objects kustomize generates: the Secret from a file the operator writes (git-ignored).
    ns_all = kust.get("namespace")
    for g in kust.get("secretGenerator", []):
        keys = [f.split("=", 1)[0] for f in g.get("files", [])] + [l.split("=", 1)[0] for l in g.get("literals", [])]
        if not (kust.get("generatorOptions", {}).get("disableNameSuffixHash") or g.get("options", {}).get("disableNameSuffixHash")):
            err(f"k8s/kustomization.yaml: secretGenerator {g['name']} needs disableNameSuffixHash (the pods name it)")
        docs.append(("kustomization.yaml", {"kind": "Secret", "metadata": {"name": g["name"], "namespace": ns_all}, "data": {k: "" for k in keys}}))
    if any(d["kind"] == "Secret" and d.get("stringData", {}).get("token") == "" for _, d in docs):
        err("k8s: an empty token Secret would overwrite the operator's token at every apply")
    # Every gripper file is applied.
    for g in sorted(k8s.glob("gripper-*.yaml")):
        if g.name not in kust["resources"]:
            err(f"k8s/{g.name} is not listed under resources in kustomization.yaml")
    defined = {(d["kind"], d["metadata"].get("namespace"), d["metadata"]["name"]): d for _, d in docs}
    namespaces = {d["metadata"]["name"] for _, d in docs if d["kind"] == "Namespace"}
    pods = []
    for res, d in docs:
        ns = d["metadata"].get("namespace")
        where = f"k8s/{res}: {d['kind']}/{d['metadata']['name']}"
        if d["kind"] != "Namespace" and ns not in namespaces:
            err(f"{where}: namespace {ns!r} is not defined")
        if d["kind"] in ("Deployment", "StatefulSet"):
            sel = d["spec"]["selector"]["matchLabels"]
            tmpl = d["spec"]["template"]
            labels = tmpl["metadata"]["labels"]
            if any(labels.get(k) != v for k, v in sel.items()):
                err(f"{where}: selector {sel} does not match the pod labels {labels}")
            if d["kind"] == "Deployment" and d["spec"].get("replicas", 1) == 1:
                if d["spec"].get("strategy", {}).get("type") != "Recreate":
                    err(f"{where}: one controller per spring needs strategy Recreate")
            pods.append((where, ns, tmpl))
            spec = tmpl["spec"]
            volumes = {v["name"]: v for v in spec.get("volumes", [])}
            for c in spec["containers"]:
                ports = {p.get("name") for p in c.get("ports", [])} | {p["containerPort"] for p in c.get("ports", [])}
                for m in c.get("volumeMounts", []):
                    if m["name"] not in volumes:
                        err(f"{where}: volumeMount {m['name']} has no volume")
                for probe in ("startupProbe", "livenessProbe", "readinessProbe"):
                    port = c.get(probe, {}).get("httpGet", {}).get("port")
                    if port is not None and port not in ports:
                        err(f"{where}: {probe} port {port!r} is not a container port")
                for e in c.get("env", []):
                    ref = e.get("valueFrom", {}).get("secretKeyRef")
                    if ref:
                        s = defined.get(("Secret", ns, ref["name"]))
                        if s is None:
                            err(f"{where}: env {e['name']} refers to missing Secret {ref['name']}")
                        elif ref["key"] not in {**s.get("data", {}), **s.get("stringData", {})}:
                            err(f"{where}: Secret {ref['name']} has no key {ref['key']}")
                sc = c.get("securityContext", {})
                if not sc.get("runAsNonRoot"):
                    err(f"{where}: container {c['name']} should run as non-root")
            for v in volumes.values():
                if "configMap" in v and ("ConfigMap", ns, v["configMap"]["name"]) not in defined:
                    err(f"{where}: volume {v['name']}: ConfigMap {v['configMap']['name']} is not defined")
                if "secret" in v and ("Secret", ns, v["secret"]["secretName"]) not in defined:
                    err(f"{where}: volume {v['name']}: Secret {v['secret']['secretName']} is not defined")
                pvc = v.get("persistentVolumeClaim")
                if pvc and ("PersistentVolumeClaim", ns, pvc["claimName"]) not in defined:
                    err(f"{where}: volume {v['name']}: PVC {pvc['claimName']} is not defined")
    for res, d in docs:
        if d["kind"] != "Service":
            continue
        sel = d["spec"]["selector"]
        ns = d["metadata"].get("namespace")
        targets = [t for _, pns, t in pods if pns == ns and all(t["metadata"]["labels"].get(k) == v for k, v in sel.items())]
        if not targets:
            err(f"k8s/{res}: Service {d['metadata']['name']} selects no pod template")
        for p in d["spec"]["ports"]:
            tp = p.get("targetPort", p["port"])
            for t in targets:
                names = {q.get("name") for c in t["spec"]["containers"] for q in c.get("ports", [])}
                nums = {q["containerPort"] for c in t["spec"]["containers"] for q in c.get("ports", [])}
                if tp not in names | nums:
                    err(f"k8s/{res}: Service port {p['name']} targets {tp!r}, not a container port")
    # The ServiceMonitor (outside the kustomization) must select the Services.
    sm = yaml.safe_load((k8s / "servicemonitor.yaml").read_text())
    svc_labels = [d["metadata"].get("labels", {}) for _, d in docs if d["kind"] == "Service"]
    want = sm["spec"]["selector"]["matchLabels"]
    if not any(all(lab.get(k) == v for k, v in want.items()) for lab in svc_labels):
        err("k8s/servicemonitor.yaml selects no Service")
    svc_ports = {p["name"] for _, d in docs if d["kind"] == "Service" for p in d["spec"]["ports"]}
    for ep in sm["spec"]["endpoints"]:
        if ep["port"] not in svc_ports:
            err(f"k8s/servicemonitor.yaml: endpoint port {ep['port']} is not a Service port name")


def check_compose() -> None:
    compose = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    for name, svc in compose["services"].items():
        for v in svc.get("volumes", []):
            src = v.split(":")[0]
            if src.startswith((".", "/")) and not (DEPLOY / src).exists():
                err(f"docker-compose.yml: {name} mounts {src}, which does not exist")
            elif not src.startswith((".", "/")) and src not in compose.get("volumes", {}):
                err(f"docker-compose.yml: {name} uses undeclared volume {src}")
        for s in svc.get("secrets", []):
            if s not in compose.get("secrets", {}):
                err(f"docker-compose.yml: {name} uses undeclared secret {s}")
        for p in svc.get("ports", []):
            if not str(p).startswith("127.0.0.1:"):
                err(f"docker-compose.yml: {name} publishes {p} beyond loopback")
    prom = yaml.safe_load((DEPLOY / "prometheus" / "prometheus.yml").read_text())
    for rf in prom.get("rule_files", []):
        if not (DEPLOY / "prometheus" / rf).exists():
            err(f"prometheus.yml: rule file {rf} is not in deploy/prometheus/")
    targets = [t for sc in prom["scrape_configs"] if sc["job_name"] == "smagrip" for c in sc["static_configs"] for t in c["targets"]]
    if "smagrip:8080" not in targets:
        err("prometheus.yml: job smagrip does not scrape the compose service smagrip:8080")


def dashboard_exprs() -> list[str]:
    dash = json.loads((DEPLOY / "grafana" / "dashboards" / "smagrip.json").read_text())
    ds = yaml.safe_load((DEPLOY / "grafana" / "provisioning" / "datasources" / "prometheus.yml").read_text())
    uid = ds["datasources"][0]["uid"]
    ids = [p["id"] for p in dash["panels"]]
    if len(ids) != len(set(ids)):
        err("grafana dashboard: duplicate panel ids")
    exprs = []
    for p in dash["panels"]:
        if p["type"] == "row":
            continue
        if p.get("datasource", {}).get("uid") != uid:
            err(f"grafana dashboard: panel {p['title']!r} uses datasource {p.get('datasource')}, not {uid}")
        for t in p.get("targets", []):
            exprs.append(t["expr"])
    return exprs


def alert_exprs() -> list[str]:
    rules = yaml.safe_load((DEPLOY / "prometheus" / "alerts.yml").read_text())
    return [r["expr"] for g in rules["groups"] for r in g["rules"]]


def exported_names(metrics_file: str | None) -> set[str]:
    if metrics_file:
        text = pathlib.Path(metrics_file).read_text()
        return set(re.findall(r"^# TYPE (smagrip_\w+) ", text, re.M))
    src = (ROOT / "src" / "server" / "metrics.rs").read_text()
    return set(re.findall(r'"(smagrip_[a-z_]+)"', src))


def check_metric_names(metrics_file: str | None) -> None:
    exported = exported_names(metrics_file)
    if not exported:
        err("no smagrip_* metric found in the exposition")
        return
    for where, exprs in (("grafana dashboard", dashboard_exprs()), ("alerts.yml", alert_exprs())):
        for e in exprs:
            for name in re.findall(r"\bsmagrip_\w+", e):
                base = re.sub(r"_(bucket|sum|count)$", "", name)
                if name not in exported and base not in exported:
                    err(f"{where}: {name} (in `{e}`) is not exported by the daemon")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--metrics", help="a /metrics scrape of the running daemon")
    args = ap.parse_args()
    check_k8s()
    check_compose()
    check_metric_names(args.metrics)
    for e in errors:
        print(f"check-deploy: {e}", file=sys.stderr)
    if not errors:
        print("check-deploy: k8s, compose, Grafana and metric names consistent")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
