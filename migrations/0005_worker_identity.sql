-- Worker identity (docs/farm.md, "Worker identity and lease rules"). A worker generates an instance id
-- once per process and presents it at every registration; the coordinator gives the same instance the
-- same worker id again, across re-registrations and restarts of the coordinator, so that the leases and
-- results it recorded under that id stay its own. `credential` names the credential the worker
-- registered with (`shared`: the campaign's shared token); an instance id is bound to it.
-- Workers that present no instance id (older or hand-written clients) get a new id at every
-- registration, as before, with a NULL instance_id.
ALTER TABLE workers ADD COLUMN instance_id TEXT;
ALTER TABLE workers ADD COLUMN credential TEXT NOT NULL DEFAULT 'shared';
CREATE UNIQUE INDEX workers_by_instance ON workers (instance_id) WHERE instance_id IS NOT NULL;
