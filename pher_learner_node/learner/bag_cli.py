"""The installed ``pher-bag``: :mod:`pher_msgs_py.tools.bag` (``info``, ``reindex``) plus ``episodes``.

``episodes DIR`` assembles the step records through the learner's
:class:`~pher_learner_node.learner.episode_assembly.EpisodeAssembler`, exactly as training from the bag does
(:func:`pher_learner_node.learner.bag_ingest.episodes_from_bags`), and lists every stored episode per sim with its
length, return :math:`\\sum_t r_t` and final success, then the drop counts. It lives here, not in
``pher_msgs_py``, because the message package must not import the learner; it reaches ``pher-bag`` as a
:class:`~pher_msgs_py.tools.bag.BagVerb`.
"""

from __future__ import annotations

import argparse
import sys

from pher_learner_node.learner.bag_ingest import BagIngestError, episodes_from_bags
from pher_msgs_py.bag.reader import BagSet
from pher_msgs_py.tools import bag


def add_episodes_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--expected-steps", type=int, default=None, help="episode length to require (default: the spec's, as live)"
    )


def cmd_episodes(bag_set: BagSet, args: argparse.Namespace) -> None:
    """Print each sim's stored episodes and the assembler's counters (nothing on stdout if ingest fails)."""
    try:
        result = episodes_from_bags([bag_set.path], expected_steps=args.expected_steps)
    except BagIngestError as error:
        print(f"pher-bag: {error}", file=sys.stderr)
        return
    by_sim: dict[str, list[str]] = {}
    for item in result.episodes:
        episode = item.episode
        by_sim.setdefault(item.sim_id, []).append(
            f"  episode {item.episode_id:>6}: steps {episode.steps:>4}  return {float(episode.reward.sum()):>10.4f}  "
            f"success {bool(episode.is_success[-1])}"
        )
    for sim in sorted(by_sim):
        print(f"{sim}: {len(by_sim[sim])} episodes")
        print("\n".join(by_sim[sim]))
    counters = result.counters
    dropped = ", ".join(f"{reason.value} {n}" for reason, n in counters.dropped.items())
    print(
        f"stored {counters.stored} episodes from {result.step_records} step records; dropped {dropped}; "
        f"republished records ignored {result.republished_ignored + counters.republished_ignored}; "
        f"malformed records {result.malformed_records}; sim restarts (respawn or re-seed) {result.sim_restarts}"
    )


EPISODES = bag.BagVerb(
    name="episodes",
    help="list and validate the episodes, as training would",
    add_arguments=add_episodes_arguments,
    run=cmd_episodes,
)


def main(argv: list[str] | None = None) -> int:
    return bag.main(argv, extra_verbs=[EPISODES])


if __name__ == "__main__":
    sys.exit(main())
