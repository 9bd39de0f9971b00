"""Workflow configuration: the schema (package data), semantic checks, per-job settings and scheduler
resources. The same functions serve the Snakefile (at parse time, before any job runs) and the ``vlaprobe``
CLI, so a bad config fails the same way from both, naming the key and what is valid.

Modules: ``schema`` (loading, defaults, ``ConfigError``), ``checks`` (``validate_config``, ``load_config``),
``selection`` (accessors), ``jobs`` (job params), ``resources`` (memory, GPUs, threads, environments),
``paths`` (result file paths shared by the rules and the CLI).
"""

from __future__ import annotations

from .schema import ConfigError, SCHEMA_PATH, apply_schema, load_schema, load_yaml
from .selection import FAMILY_POLICY_KEYS, backbone_batch_size, backbone_entry, backbone_layers, backbone_thread_counts, canonical, composite_parts, embedding_source, family_entry, family_policy, family_task_policy, first_server, goal_swap_backbones, online_probe, policy_options, primary_probe, probe_backbones, probe_data_mismatches, probe_info, probe_settings, rollout_policy_options, suite_instructions, tasks_of, text_backbones
from .checks import check_config, check_online, check_policy, describe_source, load_config, policy_chunk_size, validate_config, workflow_config
from .jobs import demo_params, diagnostic_params, diagnostic_scoring_params, learned_checkpoint, learned_model_params, online_params, preflight_enabled, preflight_params, reads_dag_checkpoint, rollout_params, trains_policy
from .paths import PROBE_OUTPUTS, RESULTS, result, shard_paths
from .resources import HEAVY_JOB, LIGHT_JOB, backbone_gpu_counts, backbone_gpus, backbone_resources, conda_env, is_vla, online_env, online_gpus, online_job_threads, online_mem_mb, online_threads, policy_gpus, policy_mem_mb

__all__ = ["ConfigError", "FAMILY_POLICY_KEYS", "HEAVY_JOB", "LIGHT_JOB", "PROBE_OUTPUTS", "RESULTS", "SCHEMA_PATH", "apply_schema", "backbone_batch_size", "backbone_entry", "backbone_gpu_counts", "backbone_gpus", "backbone_layers", "backbone_resources", "backbone_thread_counts", "canonical", "check_config", "composite_parts", "check_online", "embedding_source", "check_policy", "conda_env", "demo_params", "diagnostic_params", "diagnostic_scoring_params", "family_entry", "family_policy", "family_task_policy", "first_server", "goal_swap_backbones", "is_vla", "learned_checkpoint", "learned_model_params", "load_config", "load_schema", "load_yaml", "online_env", "online_gpus", "online_params", "online_job_threads", "online_mem_mb", "online_probe", "online_threads", "policy_gpus", "policy_mem_mb", "policy_options", "preflight_enabled", "preflight_params", "primary_probe", "probe_backbones", "probe_data_mismatches", "probe_info", "probe_settings", "reads_dag_checkpoint", "result", "rollout_params", "rollout_policy_options", "shard_paths", "suite_instructions", "tasks_of", "text_backbones", "trains_policy", "validate_config", "workflow_config", "describe_source", "policy_chunk_size"]
