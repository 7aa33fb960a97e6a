# A campaign as a Kubernetes Indexed Job: one pod per shard, results on a shared volume.
#
#   kubectl apply -f deploy/kubernetes/campaign-job.yaml      # the shards, then the merge
#   kubectl wait --for=condition=complete job/hil-campaign-merge --timeout=2h
#   kubectl logs job/hil-campaign-merge                        # the verdict; exit code = verdict
#
# The image holds the release binaries (hil, bench-controller) and the fixtures, e.g. built
# from the repository with `cargo build --release --bins` and copied into /opt/hil. Shards
# = completions = parallelism; JOB_COMPLETION_INDEX (0-based) is the shard index and
# HIL_SHARD_COUNT the number of shards (`--shard env`). A shard exits 0 when its runs were
# carried out, whatever their verdicts, so backoffLimit only retries real failures (a lost
# node); a retried pod resumes: the runs already complete on the volume are skipped.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hil-campaign-results
spec:
  accessModes: [ReadWriteMany]          # every pod writes its runs into the same directory
  resources:
    requests:
      storage: 5Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-campaign
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: registry.example.invalid/excavator-hil:latest
          workingDir: /opt/hil
          command: ["target/release/hil", "campaign", "fixtures/campaigns/bucket_faults.toml",
                    "--shard", "env", "-j", "2", "--out", "/results/bucket_faults"]
          env:
            - name: HIL_SHARD_COUNT
              value: "4"                # = completions
            # The binaries were built elsewhere: the bench protocol's default binding and
            # DBC are in the image's copy of the fixtures.
            - name: HIL_DEFAULT_BINDING
              value: /opt/hil/fixtures/bindings/bench.toml
            - name: HIL_BENCH_DBC
              value: /opt/hil/fixtures/bench.dbc
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {cpu: "2", memory: 2Gi}
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hil-campaign-results}
---
# The merge's init container waits on the shards' Job with `kubectl wait`: it may read Jobs
# in this namespace, nothing else.
apiVersion: v1
kind: ServiceAccount
metadata:
  name: hil-campaign-watcher
---
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: hil-campaign-watcher
rules:
  - apiGroups: [batch]
    resources: [jobs]
    verbs: [get, list, watch]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: hil-campaign-watcher
subjects:
  - kind: ServiceAccount
    name: hil-campaign-watcher
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: hil-campaign-watcher
---
# The merge: waits for the shards (an init container polls the Job), then writes
# campaign.csv, campaign.json, summary.md and junit.xml into the same directory.
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-campaign-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      serviceAccountName: hil-campaign-watcher   # may `get` jobs in this namespace
      initContainers:
        - name: wait-for-shards
          image: bitnami/kubectl:latest
          command: ["kubectl", "wait", "--for=condition=complete", "job/hil-campaign", "--timeout=6h"]
      containers:
        - name: merge
          image: registry.example.invalid/excavator-hil:latest
          workingDir: /opt/hil
          command: ["target/release/hil", "campaign", "merge", "/results/bucket_faults",
                    "--out", "/results/bucket_faults"]
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hil-campaign-results}
