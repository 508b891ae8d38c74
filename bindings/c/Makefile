# make -C bindings/c test: builds the library (cargo, release), the C example
# against its static and its shared form with cc, runs both, then runs the static
# one under valgrind (no leak, no memory error) when valgrind is installed.
# VALGRIND=required fails instead of skipping when it is not (what CI sets).

CARGO ?= cargo
CC ?= cc
CFLAGS ?= -O2 -g -Wall -Wextra -Werror -std=c11
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
TARGET_DIR := $(if $(CARGO_TARGET_DIR),$(CARGO_TARGET_DIR),$(ROOT)/target)
LIB := $(TARGET_DIR)/release
OUT := $(TARGET_DIR)/c-example
HERE := $(ROOT)/bindings/c

.PHONY: lib test clean

test: lib
	mkdir -p $(OUT)
	$(CC) $(CFLAGS) -I$(HERE)/include $(HERE)/examples/embed.c $(LIB)/libconfluent_c.a -lm -lpthread -ldl -o $(OUT)/embed_static
	$(CC) $(CFLAGS) -I$(HERE)/include $(HERE)/examples/embed.c -L$(LIB) -lconfluent_c -Wl,-rpath,$(LIB) -lm -o $(OUT)/embed_shared
	$(OUT)/embed_static
	$(OUT)/embed_shared
	@if command -v valgrind >/dev/null 2>&1; then \
	  valgrind --quiet --leak-check=full --show-leak-kinds=definite,indirect \
	    --errors-for-leak-kinds=definite,indirect --error-exitcode=1 $(OUT)/embed_static \
	  && echo "valgrind: no leaks, no memory errors"; \
	elif [ "$(VALGRIND)" = required ]; then \
	  echo "valgrind not found (VALGRIND=required)" >&2; exit 1; \
	else \
	  echo "valgrind not found: leak check skipped"; \
	fi

lib:
	cd $(ROOT) && $(CARGO) build --release --quiet -p confluent-c

clean:
	rm -rf $(OUT)
