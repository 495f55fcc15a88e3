# A training job of 4 simworkers sharing one curriculum on the server above.
# Each pod is one worker; their episodes feed the same PLR scores.
apiVersion: batch/v1
kind: Job
metadata:
  name: cl4ad-train-plr
spec:
  parallelism: 4
  completions: 4
  completionMode: Indexed
  backoffLimit: 8
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: simworker
          image: cl4ad/simworker:0.1.0 # cargo build --release -p cl4ad-simworker
          args:
            - train
            - --server=http://cl4ad-server:50051
            - --curriculum=job-plr-maxmc
            - --worker-id=$(JOB_COMPLETION_INDEX)
            - --out=/runs/$(JOB_COMPLETION_INDEX)
          env:
            - name: JOB_COMPLETION_INDEX
              valueFrom:
                fieldRef: {fieldPath: "metadata.annotations['batch.kubernetes.io/job-completion-index']"}
          resources:
            requests: {cpu: "8", memory: 8Gi}
          volumeMounts:
            - {name: runs, mountPath: /runs}
      volumes:
        - name: runs
          emptyDir: {}
