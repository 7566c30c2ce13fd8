# mk/mutate.mk - mutation testing (docs/RELIABILITY.md, "Mutation testing").
#
#   make mutate        every mutant of tests/mutants.txt, each applied alone
#                      to a scratch copy, built, and run against the tests
#                      the list names; a survivor fails the target
#   make mutate-fast   the mutants marked "fast: yes" (part of check-all)
#   make mutate-check  only that every mutant's snippet is found once in
#                      the source (make lint runs this)
#
# MUTATE_JOBS, MUTATE_TIMEOUT and MUTATE_KEEP: see scripts/mutate.sh.
# The scratch copy builds with this Makefile's defaults in its own build/,
# so nothing here touches $(BUILD).

.PHONY: mutate mutate-fast mutate-check

mutate:
	@scripts/mutate.sh

mutate-fast:
	@scripts/mutate.sh -f

mutate-check:
	@scripts/mutate.sh -c
