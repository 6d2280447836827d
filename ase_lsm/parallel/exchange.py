"""Point-to-point exchange with the stencil neighbours only (never through rank 0).

Every message is a numpy buffer sent with the uppercase non-blocking calls
(``Irecv`` posted first, then ``Isend``, then ``Waitall``), one message per distinct
neighbour rank and phase, so there is no ordering constraint and no deadlock between
pairs. Rows of several arrays of different dtypes travel as one byte buffer
(:func:`pack_rows` / :func:`unpack_rows`); each phase first exchanges the row counts.

``Exchanger.bytes_sent`` / ``messages_sent`` count every payload byte and message this
rank sent (counts included), for the benchmark's per-step communication volume.
"""
import time

import numpy as np
from mpi4py import MPI

from .comm import WAITED, wait_all

TAG_COUNT = 11
TAG_ROWS = 12
TAG_GHOST_X = 13
TAG_ROWS_SIZED = 14


def layout_of(arrays):
    """[(name, dtype, tail shape, bytes per row)] of a dict of arrays, sorted by name."""
    out = []
    for name in sorted(arrays):
        a = arrays[name]
        tail = tuple(a.shape[1:])
        nbytes = a.dtype.itemsize * int(np.prod(tail, dtype=np.int64))
        out.append((name, a.dtype, tail, nbytes))
    return out


def pack_rows(arrays, layout, rows):
    """Rows ``rows`` of every array of ``layout`` as one contiguous uint8 buffer."""
    n = len(rows)
    width = sum(lay[3] for lay in layout)
    buf = np.empty((n, width), dtype=np.uint8)
    col = 0
    for name, dtype, tail, nb in layout:
        if nb:
            part = np.ascontiguousarray(arrays[name][rows])
            buf[:, col:col + nb] = part.view(np.uint8).reshape(n, nb)
        col += nb
    return buf.reshape(-1)


def unpack_rows(buf, layout, n):
    """Inverse of :func:`pack_rows`: dict name -> (n, *tail) array."""
    width = sum(lay[3] for lay in layout)
    b = buf.reshape(n, width)
    out = {}
    col = 0
    for name, dtype, tail, nb in layout:
        part = np.ascontiguousarray(b[:, col:col + nb])
        out[name] = part.view(dtype).reshape((n,) + tail)
        col += nb
    return out


class Exchanger:
    """Non-blocking exchange of variable-size row blocks with a fixed set of neighbours."""

    def __init__(self, comm, neighbours):
        self.comm = comm
        self.neighbours = list(neighbours)
        self.bytes_sent = 0
        self.messages_sent = 0

    def counts(self, send_counts, width=1, neighbours=None):
        """Exchange int64 vectors of length ``width``: dict q -> received vector.

        ``neighbours``: a subset of the neighbours (it must be symmetric: q lists
        this rank iff this rank lists q); default all."""
        nbrs = self.neighbours if neighbours is None else neighbours
        reqs, recv = [], {}
        for q in nbrs:
            recv[q] = np.zeros(width, dtype=np.int64)
            reqs.append(self.comm.Irecv(recv[q], source=q, tag=TAG_COUNT))
        for q in nbrs:
            v = np.ascontiguousarray(send_counts[q], dtype=np.int64)
            reqs.append(self.comm.Isend(v, dest=q, tag=TAG_COUNT))
            self.bytes_sent += v.nbytes
            self.messages_sent += 1
        wait_all(reqs)
        return recv

    def buffers(self, send, recv_nbytes, tag=TAG_ROWS, neighbours=None):
        """Exchange uint8 buffers: ``send[q]`` out, ``recv_nbytes[q]`` bytes in."""
        nbrs = self.neighbours if neighbours is None else neighbours
        reqs, recv = [], {}
        for q in nbrs:
            recv[q] = np.empty(int(recv_nbytes[q]), dtype=np.uint8)
            reqs.append(self.comm.Irecv(recv[q], source=q, tag=tag))
        for q in nbrs:
            b = send[q]
            reqs.append(self.comm.Isend(b, dest=q, tag=tag))
            self.bytes_sent += b.nbytes
            self.messages_sent += 1
        wait_all(reqs)
        return recv

    def rows(self, blocks, layouts, neighbours=None):
        """Send row blocks to every neighbour and receive theirs.

        blocks : dict q -> list (one per layout) of (arrays, rows) to send to q
        layouts : list of layouts (the same on every rank)
        neighbours : the neighbours to talk to (a symmetric subset; default all)
        Returns dict q -> list of dicts name -> array (one per layout).
        """
        nbrs = self.neighbours if neighbours is None else list(neighbours)
        nl = len(layouts)
        widths = [sum(lay[3] for lay in layout) for layout in layouts]
        send_counts = {q: [len(rows) for _, rows in blocks[q]] for q in nbrs}
        counts = self.counts(send_counts, width=nl, neighbours=nbrs)
        send, nbytes = {}, {}
        for q in nbrs:
            parts = [pack_rows(arrs, layouts[k], rows)
                     for k, (arrs, rows) in enumerate(blocks[q])]
            send[q] = np.concatenate(parts) if parts else np.zeros(0, np.uint8)
            nbytes[q] = sum(int(counts[q][k]) * widths[k] for k in range(nl))
        got = self.buffers(send, nbytes, neighbours=nbrs)
        out = {}
        for q in nbrs:
            off = 0
            res = []
            for k in range(nl):
                n = int(counts[q][k])
                nb = n * widths[k]
                res.append(unpack_rows(got[q][off:off + nb], layouts[k], n))
                off += nb
            out[q] = res
        return out

    def rows_sized(self, blocks, layouts, neighbours=None, tag=TAG_ROWS_SIZED):
        """:meth:`rows` in one message per neighbour: the row counts travel in a
        header of the same byte buffer, and the receiver learns the size from the
        message itself (``Mprobe`` / ``Mrecv``), so there is no count round.

        Same arguments and result as :meth:`rows`.
        """
        nbrs = self.neighbours if neighbours is None else list(neighbours)
        nl = len(layouts)
        widths = [sum(lay[3] for lay in layout) for layout in layouts]
        reqs, sends = [], []
        for q in nbrs:
            head = np.array([len(rows) for _, rows in blocks[q]],
                            dtype=np.int64).view(np.uint8)
            parts = [head] + [pack_rows(arrs, layouts[k], rows)
                              for k, (arrs, rows) in enumerate(blocks[q])]
            b = np.concatenate(parts)
            sends.append(b)
            reqs.append(self.comm.Isend(b, dest=q, tag=tag))
            self.bytes_sent += b.nbytes
            self.messages_sent += 1
        out = {}
        for q in nbrs:
            status = MPI.Status()
            t0 = time.perf_counter()
            msg = self.comm.Mprobe(source=q, tag=tag, status=status)
            WAITED[0] += time.perf_counter() - t0
            buf = np.empty(status.Get_count(MPI.BYTE), dtype=np.uint8)
            msg.Recv(buf)
            counts = buf[:8 * nl].view(np.int64)
            off = 8 * nl
            res = []
            for k in range(nl):
                n = int(counts[k])
                nb = n * widths[k]
                res.append(unpack_rows(buf[off:off + nb], layouts[k], n))
                off += nb
            out[q] = res
        wait_all(reqs)
        return out

    def start_ghost_refresh(self, x_all, q_all, export, recv_slices, sendbuf,
                            recvbuf):
        """Post the per-step refresh (:meth:`ghost_positions`, or with ``q_all``
        :meth:`ghost_state`) without waiting: returns a handle for
        :meth:`finish_ghost_refresh`. Lets the messages travel while the caller is in
        a collective (the per-step flags ``Allreduce``)."""
        reqs = []
        rot = q_all is not None
        for q in self.neighbours:
            sl = recv_slices[q]
            if sl.stop > sl.start:
                dst = recvbuf[q] if rot else x_all[sl]
                reqs.append(self.comm.Irecv(dst, source=q, tag=TAG_GHOST_X))
        for q in self.neighbours:
            e = export[q]
            if len(e):
                b = sendbuf[q]
                if rot:
                    b[:, :3] = x_all[e]
                    b[:, 3:] = q_all[e]
                else:
                    np.take(x_all, e, axis=0, out=b)
                reqs.append(self.comm.Isend(b, dest=q, tag=TAG_GHOST_X))
                self.bytes_sent += b.nbytes
                self.messages_sent += 1
        return reqs, x_all, q_all, recv_slices, recvbuf

    def finish_ghost_refresh(self, handle, install=True):
        """Wait for a posted refresh; ``install``: (rotational) copy the received rows
        into the ghost rows (positions are received in place)."""
        reqs, x_all, q_all, recv_slices, recvbuf = handle
        wait_all(reqs)
        if install and q_all is not None:
            for q in self.neighbours:
                sl = recv_slices[q]
                if sl.stop > sl.start:
                    rb = recvbuf[q]
                    x_all[sl] = rb[:, :3]
                    q_all[sl] = rb[:, 3:]

    def ghost_positions(self, x_all, export, recv_slices, sendbuf):
        """Per-step refresh: x of exported rows out, ghost rows of x_all in (in place).

        export : dict q -> local row indices sent to q; recv_slices : dict q -> slice of
        x_all holding q's ghosts (contiguous rows, so MPI writes straight into x_all);
        sendbuf : dict q -> preallocated (len(export[q]), 3) float64 buffers.
        """
        reqs = []
        for q in self.neighbours:
            sl = recv_slices[q]
            if sl.stop > sl.start:
                reqs.append(self.comm.Irecv(x_all[sl], source=q, tag=TAG_GHOST_X))
        for q in self.neighbours:
            e = export[q]
            if len(e):
                b = sendbuf[q]
                np.take(x_all, e, axis=0, out=b)
                reqs.append(self.comm.Isend(b, dest=q, tag=TAG_GHOST_X))
                self.bytes_sent += b.nbytes
                self.messages_sent += 1
        wait_all(reqs)

    def ghost_state(self, x_all, q_all, export, recv_slices, sendbuf, recvbuf):
        """Per-step refresh of positions *and* orientations (rotational scenes): one
        message per neighbour, rows ``[x (3), q (4)]``; the received rows are copied
        into the ghost rows of ``x_all`` and ``q_all``.

        sendbuf / recvbuf : dict q -> preallocated (rows, 7) float64 buffers.
        """
        reqs = []
        for q in self.neighbours:
            sl = recv_slices[q]
            if sl.stop > sl.start:
                reqs.append(self.comm.Irecv(recvbuf[q], source=q, tag=TAG_GHOST_X))
        for q in self.neighbours:
            e = export[q]
            if len(e):
                b = sendbuf[q]
                b[:, :3] = x_all[e]
                b[:, 3:] = q_all[e]
                reqs.append(self.comm.Isend(b, dest=q, tag=TAG_GHOST_X))
                self.bytes_sent += b.nbytes
                self.messages_sent += 1
        wait_all(reqs)
        for q in self.neighbours:
            sl = recv_slices[q]
            if sl.stop > sl.start:
                rb = recvbuf[q]
                x_all[sl] = rb[:, :3]
                q_all[sl] = rb[:, 3:]
