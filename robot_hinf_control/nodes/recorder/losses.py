"""What the recorder counts of what it could not record: the samples lost on a tracked
topic, from the gaps in its publisher's DDS sequence numbers; kept in the bag (``custom_data``
``recorder_losses``, in-file at once when a new loss comes) and in the recorder's
/diagnostics.
"""

from __future__ import annotations

import yaml

from ...bag import cdr
from .progress import PROGRESS_TOPICS
from .subscriptions import RecordedTopic

# one publisher each: a gap in its DDS publication sequence numbers is a lost sample
TRACKED_TOPICS = PROGRESS_TOPICS + ('controller/parameter_estimates', '/clock')


class Losses:
    """Part of Recorder: loss counting, its record in the bag, the recorder's diagnostics."""

    def _sequence(self, s: RecordedTopic, seq):
        """Count the samples lost before this one from the writer's sequence numbers."""
        last = s.last_seq
        s.last_seq = seq
        if last is None or s.untracked:
            return
        if seq > last + 1:
            n = seq - last - 1
            s.lost += n
            s.gaps += 1
            self._lost_window += n
            # each topic's loss at once, then at most every 5 s
            self._loss_log.throttled(
                s.topic,
                f'{s.topic}: {n} samples lost before this one '
                f'(sequence {last + 1}..{seq - 1}); {s.lost} lost so '
                f'far in {s.gaps} gaps: the recorder fell behind '
                'the keep-last depth',
            )
        # seq <= last: a new writer (a restarted node): its numbering starts again

    def losses(self):
        """{topic: {recorded, lost, gaps[, note]}} of the tracked topics that were seen."""
        out = {}
        for s in self.subs:
            if s.tracked and (s.count or s.lost):
                d = {'recorded': s.count, 'lost': s.lost, 'gaps': s.gaps}
                if s.untracked:
                    d['note'] = s.untracked
                out[s.topic] = d
        return out

    def _save_losses(self, force=False):
        text = yaml.safe_dump(self.losses(), sort_keys=True)
        if force or text != self._losses_saved:
            self._losses_saved = text
            lost = sum(s.lost for s in self.subs)
            # a new loss goes into the file's own rosbag2 record at once (at most every
            # second): a SIGKILLed recording keeps its count, which --recover reads (the
            # metadata.yaml snapshot may be older or cut)
            new_loss = lost != self._lost_saved and not force
            self._lost_saved = lost
            self.writer.update_custom_data({'recorder_losses': text}, write_record=new_loss)

    def publish_diagnostics(self, now):
        lost = sum(s.lost for s in self.subs)
        recorded = sum(s.count for s in self.subs)
        if self.warnings:
            level, msg = 2, '; '.join(self.warnings.values())
        elif self._lost_window:
            level, msg = (
                1,
                (
                    f'{self._lost_window} samples lost in the last second ({lost} in '
                    'all): the recorder falls behind; see lost_<topic>'
                ),
            )
        else:
            level, msg = 0, 'recording'
        self._lost_window = 0
        values = {'recorded_total': recorded, 'lost_total': lost}
        for s in self.subs:
            if s.tracked:
                key = s.topic.strip('/').replace('/', '.')
                values[f'recorded_{key}'] = s.count
                values[f'lost_{key}'] = s.lost
        p = self.progress_ns()
        values['progress_stamp_ns'] = p if p is not None else -1
        self.pub_diag.publish(
            cdr.encode_diagnostic_array(
                self.node.get_clock().now().nanoseconds,
                [(level, self.node.get_fully_qualified_name(), msg, 'bag_recorder', values)],
            )
        )
